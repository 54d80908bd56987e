# A 3-axis joystick like seed 000's (x, y and twist; a trigger and thumb buttons): axes 0 x, 1 y, 2 twist
# (Joy's sign: +1 left / forward / twist left).  Buttons 0 trigger (deadman), 1-5 thumb buttons.
# Three axes cannot give six commands an axis each, and the controller applies every command in IDLE, so none
# may share one: x and y jog the stage (the poke), the twist turns the wire (mode I); stage z, the feed and the
# pusher have none (-1): mode II's feed needs a second device (or the console).
teleop:
  axes: {stage_x: 0, stage_y: 1, stage_z: -1, angle: 2, feed: -1, stent: -1}
  scales:
    stage_x: -0.5e-3      # [m/s] stick right -> +x
    stage_y: 0.5e-3       # [m/s] stick forward -> +y
    angle: 0.1            # [rad/s] twist left -> counter-clockwise
  trigger_axes: []
  enable_button: 0
  require_enable_button: true
  buttons: {idle: 1, orient: 2, advance: 3, auto_orient: 4, estop: 5}
  deadzone: 0.05          # [-]
  timeout: 0.1            # [s]
