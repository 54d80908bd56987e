# ctr_control teleop_node parameters (ROS 2 params file; defaults of TeleopNode = teleop.yaml). SI units.
# The map in teleop_twist_joy's schema (ctr_control.teleop); teleop_config: a device's YAML instead
# (share/ctr_control/config/teleop_xbox.yaml, teleop_playstation.yaml, teleop_3axis.yaml).
teleop:
  ros__parameters:
    rate_hz: 50.0                   # [Hz] operator/command
    teleop_config: ""               # [path] a device's teleop YAML; "" = the parameters below
    axis_stage_x: 0                 # Joy.axes index per command, -1 = unused
    axis_stage_y: 1
    axis_stage_z: 2
    axis_angle: 3
    axis_feed: 4
    axis_stent: 5
    scale_stage_x: 0.5e-3           # [m/s] at full deflection, signed
    scale_stage_y: 0.5e-3           # [m/s]
    scale_stage_z: 0.5e-3           # [m/s]
    scale_angle: 0.1                # [rad/s]
    scale_feed: 0.5e-3              # [m/s]
    scale_stent: 0.5e-3             # [m/s]
    trigger_axes: [-1]              # axes resting at +1 released (-1 = none)
    enable_button: 0                # [-] Joy.buttons index of the deadman
    require_enable_button: true
    button_idle: 1
    button_orient: 2
    button_advance: 3
    button_auto_orient: 4
    button_estop: -1
    deadzone: 0.05                  # [-] fraction of full deflection
    timeout_s: 0.1                  # [s] joystick silent -> zero command
    vessel_direction: [0.0, 0.0, 0.0]   # [-] x_T (frame O) sent with mode requests; zero keeps the controller's
