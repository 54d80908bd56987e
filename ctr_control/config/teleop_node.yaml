# ctr_control teleop_node parameters (ROS 2 params file; defaults of TeleopNode = teleop.yaml). SI units.
teleop:
  ros__parameters:
    rate_hz: 50.0                   # [Hz] operator/command
    stage_scale_mps: 0.5e-3         # [m/s] stage jog at full deflection
    angle_scale_radps: 0.1          # [rad/s] wire angle rate at full deflection
    feed_scale_mps: 0.5e-3          # [m/s] guide-wire feed at full deflection
    stent_scale_mps: 0.5e-3         # [m/s] stent pusher at full deflection
    deadzone: 0.05                  # [-] fraction of full deflection
    timeout_s: 0.1                  # [s] joystick silent -> zero command
    deadman_button: 0               # [-] Joy.buttons index of the deadman
    vessel_direction: [0.0, 0.0, 0.0]   # [-] x_T (frame O) sent with mode requests; zero keeps the controller's
