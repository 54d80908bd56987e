# ctr_control teleop: joystick (sensor_msgs/Joy) -> ctr_msgs/OperatorCommand (ctr_control.teleop).  SI units.
# The default 6-axis, 5-button map, which the scripted joystick of the demo plays (ctr_sim joystick_script); for
# real devices see teleop_xbox.yaml, teleop_playstation.yaml and teleop_3axis.yaml.
teleop:
  axes:                   # command -> Joy.axes index (-1 = unused); each command an axis of its own
    stage_x: 0
    stage_y: 1
    stage_z: 2
    angle: 3
    feed: 4
    stent: 5
  scales:                 # value at full deflection, signed (negative inverts the axis)
    stage_x: 0.5e-3       # [m/s] stage jog (robot.yaml stage max_velocity 2 mm/s)
    stage_y: 0.5e-3       # [m/s]
    stage_z: 0.5e-3       # [m/s]
    angle: 0.1            # [rad/s] wire angle rate (angle tube 1 mm/s / r_I 9.55 mm = 0.105 rad/s)
    feed: 0.5e-3          # [m/s] guide-wire feed
    stent: 0.5e-3         # [m/s] stent pusher
  trigger_axes: []        # axes that rest at +1 (released) and read -1 pressed: counted from 0 to 1
  enable_button: 0        # deadman: nothing moves unless it is held
  require_enable_button: true
  buttons: {idle: 1, orient: 2, advance: 3, auto_orient: 4, estop: -1}   # Joy.buttons index, -1 = unused
  deadzone: 0.05          # [-] fraction of full deflection ignored around zero
  timeout: 0.1            # [s] joystick silent this long -> zero command (the controller's own limit is 100 ms)
