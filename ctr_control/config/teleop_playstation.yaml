# A PlayStation-style pad (DualShock 4 / DualSense) through ROS joy / ctr_control joy_node (SDL joystick order):
# axes 0 LX, 1 LY, 2 L2, 3 RX, 4 RY, 5 R2, 6 D-pad x, 7 D-pad y (Joy's sign: +1 left / up; L2 / R2 +1 released);
# buttons 0 Cross, 1 Circle, 2 Triangle, 3 Square, 4 L1, 5 R1, 6 L2, 7 R2, 8 Share, 9 Options, 10 PS, 11 L3, 12 R3.
# Deadman R1; sticks and D-pad as teleop_xbox.yaml; Circle / Square / Triangle: IDLE / ORIENT / ADVANCE, L1
# auto-orient, Share E-STOP; L2 / R2 declared triggers that drive nothing.
teleop:
  axes: {stage_x: 0, stage_y: 1, stage_z: 7, angle: 3, feed: 4, stent: 6}
  scales:
    stage_x: -0.5e-3      # [m/s]
    stage_y: 0.5e-3       # [m/s]
    stage_z: 0.5e-3       # [m/s]
    angle: -0.1           # [rad/s]
    feed: 0.5e-3          # [m/s]
    stent: -0.5e-3        # [m/s]
  trigger_axes: [2, 5]
  enable_button: 5
  require_enable_button: true
  buttons: {idle: 1, orient: 3, advance: 2, auto_orient: 4, estop: 8}
  deadzone: 0.1           # [-]
  timeout: 0.1            # [s]
