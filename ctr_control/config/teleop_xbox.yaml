# An Xbox-style pad through ROS joy / ctr_control joy_node (SDL joystick order): axes 0 LX, 1 LY, 2 LT, 3 RX,
# 4 RY, 5 RT, 6 D-pad x, 7 D-pad y (Joy's sign: +1 left / up; triggers +1 released, -1 pressed); buttons 0 A, 1 B,
# 2 X, 3 Y, 4 LB, 5 RB, 6 Back, 7 Start, 8 Guide, 9 LS, 10 RS.
# Deadman RB; left stick jogs the stage in x / y, the D-pad's up/down in z; right stick x turns the wire (mode I),
# right stick y feeds it (mode II), the D-pad's left/right pushes the stent; B / X / Y: IDLE / ORIENT / ADVANCE,
# LB auto-orient, Back E-STOP.  The triggers are declared as such and drive nothing: released they read +1, which an
# undeclared axis map would take as full deflection.
teleop:
  axes: {stage_x: 0, stage_y: 1, stage_z: 7, angle: 3, feed: 4, stent: 6}
  scales:
    stage_x: -0.5e-3      # [m/s] stick right (Joy -1) -> +x
    stage_y: 0.5e-3       # [m/s] stick up -> +y
    stage_z: 0.5e-3       # [m/s] D-pad up -> +z
    angle: -0.1           # [rad/s] stick right -> clockwise as seen (negative theta rate)
    feed: 0.5e-3          # [m/s] stick up -> feed in
    stent: -0.5e-3        # [m/s] D-pad right -> push
  trigger_axes: [2, 5]
  enable_button: 5
  require_enable_button: true
  buttons: {idle: 1, orient: 2, advance: 3, auto_orient: 4, estop: 6}
  deadzone: 0.1           # [-] a pad's sticks rest less exactly than a surgical joystick's
  timeout: 0.1            # [s]
