# The simulator's truth, stamped like the image it belongs to (docs/architecture.md). Only ctr_sim and tests may subscribe.
std_msgs/Header header
float64 exit_angle            # theta_L1 [rad]
float64 tip_angle             # theta_L2 [rad]
geometry_msgs/Point exit      # A [m], frame O
geometry_msgs/Point tip       # B [m], frame O
geometry_msgs/Vector3 tip_force   # [N], frame O
bool in_contact
bool punctured                # the wire tip is inside the vessel
float64 stent_position        # stent's distance from A along the wire [m]
