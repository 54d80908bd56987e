# ctr_console console_node: the operator's web console (ctr_console/console_node.py).  Every parameter with its
# default; the suite's values are in share/ctr_sim/config/suite.yaml (section ctr_console).  SI units.
console:
  ros__parameters:
    host: 127.0.0.1          # bind address; anything but loopback requires the token
    port: 8090               # TCP port (0 = any free one)
    token: ""                # required outside loopback; "" = generate one and print it
    state_rate_hz: 10.0      # [Hz] state updates per page
    frame_rate_hz: 10.0      # [Hz] live-view frames per page (at most 10)
    jpeg_quality: 80         # [1-100]
    joy_rate_hz: 50.0        # [Hz] joy while the deadman is held
    jog_timeout_s: 0.25      # [s] page silent this long -> deadman released
    teleop_config: ""        # the teleop node's map the joy messages are laid out for ("" = teleop.yaml's)
    joints_topic: measured_js
    pixel_size_m: 20.0e-6    # [m/px] the microscope's calibration (= the vision node's)
    origin_u_px: 80.0        # [px]
    origin_v_px: 380.0       # [px]
    rotation_rad: 0.0        # [rad]
    force_limit_n: 0.015     # [N] the controller's limit in ORIENT/ADVANCE
    idle_force_limit_n: 0.05 # [N] the controller's limit in IDLE
