# What the surgeon asks for, from the teleop node (joystick) or any operator console (docs/architecture.md).
std_msgs/Header header
bool enabled                  # deadman held; false means zero motion
float64 angle_rate            # mode I: requested rate of the wire angle theta_L2 [rad/s]
float64 feed_rate             # mode II: requested guide-wire feed [m/s]
float64 stent_rate            # stent pusher [m/s]
float64[3] stage_velocity     # IDLE only: direct stage jog (approach and poke) [m/s], frame W
