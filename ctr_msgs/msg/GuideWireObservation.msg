# What vision saw, in frame O (docs/architecture.md). SI units: metres, radians.
std_msgs/Header header
bool valid                 # false: nothing trustworthy in this frame; the other fields are undefined
float32 confidence         # 0..1
float64 exit_angle         # theta_L1 [rad], wire tangent where it leaves the angle tube (point A)
float64 tip_angle          # theta_L2 [rad], wire tangent at its tip (point B)
geometry_msgs/Point exit   # A [m]
geometry_msgs/Point tip    # B [m]
float64[] centerline_x     # [m] wire centreline from A to B
float64[] centerline_y
# What vision found of the hole H once the wire is fed on through it (ORIENT / ADVANCE; the kinked fit of
# ctr_vision.segment: the cantilever from A ends at H, the wire beyond H lies straight in the vessel):
bool hole_valid            # true: hole and inserted_length hold; false: no kink seen (free wire, or the tip just
                           # through the hole), the two fields are then NaN
geometry_msgs/Point hole   # H [m], frame O
float64 inserted_length    # [m] the straight part's length from H to the tip B
