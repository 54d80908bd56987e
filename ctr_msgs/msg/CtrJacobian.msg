# Tip Jacobian of the stenting robot (docs/architecture.md).
std_msgs/Header header
string[] joint_names          # the columns
uint32 rows
uint32 cols
float64[] data                # row-major; rows are tip velocity vx, vy, vz in frame O [m/s]
