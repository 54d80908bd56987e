# Defaults of ctr_sim driver_node (the simulated stage + tube-actuator driver). SI units: m, s, Hz.
# Use: ctr-run ctr_sim driver_node --ros-args --params-file share/ctr_sim/config/driver_node.yaml
driver:
  ros__parameters:
    robot_yaml: ""               # '' = share/ctr_kinematics/config/robot.yaml (joint limits)
    driver_yaml: ""              # '' = share/ctr_sim/config/driver.yaml (drive model, backlash)
    timeout_s: 0.05              # [s] servo_jv silence after which every axis decelerates and holds
    max_command_age_s: 0.1       # [s] older servo_jv (header stamp vs node clock) is dropped as stale
    true_js_rate_hz: 200.0       # [Hz] sim/true_js (carriage positions, the hidden truth); divides 1000 Hz
    throttled_rate_hz: 100.0     # [Hz] measured_js/throttled for the 10 Hz nodes; 0 = off
    diagnostics_period_s: 1.0    # [s]
    realtime_priority: 15        # SCHED_FIFO priority of the 1 kHz loop thread; 0 = normal scheduling
    realtime_executor: false     # executor + DDS threads under SCHED_FIFO too (suite.yaml: true; ctr_common.deadline)
    realtime_cpu: -1             # CPU of the compiled and DDS threads (suite.yaml: 1, beside the controller); -1 = any
    record_tap: false            # measured_js, sim/true_js also into shared-memory record taps (ctr_common.tap; suite.yaml: true)
    initial_stage_x_m: 0.0       # [m]
    initial_stage_y_m: 0.0       # [m]
    initial_stage_z_m: 0.0       # [m]
    initial_angle_tube_m: 0.0    # [m]
    initial_stent_pusher_m: 0.0  # [m]
    initial_guide_wire_m: 5.0e-3 # [m] robot.yaml wire_free_length (the node's default reads it from robot_yaml)
