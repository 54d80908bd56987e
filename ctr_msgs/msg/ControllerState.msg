# State of the mode I / mode II controller (docs/architecture.md).
std_msgs/Header header
uint8 MODE_IDLE=0
uint8 MODE_ORIENT=1           # seed mode I: change the wire angle, tip held still
uint8 MODE_ADVANCE=2          # seed mode II: tip moves along the vessel direction x_T only
uint8 MODE_FAULT=3
uint8 mode
string fault                  # why, when mode is FAULT or a command was refused
geometry_msgs/Point tip_reference
geometry_msgs/Point tip_estimate
float64 loop_rate             # measured over the last second [Hz]
float64 loop_period_p99       # [s]
