# ctr_control controller_node parameters (ROS 2 params file; defaults of ControllerNode). SI units.
# The core's own parameters (gains, timeouts not listed here) are in controller.yaml (core_config).
controller:
  ros__parameters:
    rate_hz: 1000.0                 # [Hz] control loop (seed 000 Sec. 6: 1 kHz)
    realtime_priority: 20           # SCHED_FIFO priority of the control thread; 0 = normal scheduling
    realtime_executor: false        # executor + DDS threads under SCHED_FIFO too (suite.yaml: true; ctr_common.deadline)
    realtime_cpu: -1                # CPU of the compiled and DDS threads (suite.yaml: 1, beside the driver); -1 = any
    record_tap: false               # servo_jv also into a shared-memory record tap (ctr_common.tap; suite.yaml: true)
    state_rate_hz: 50.0             # [Hz] controller/state
    core_config: ""                 # [path] controller.yaml; "" = share/ctr_control/config/controller.yaml
    robot_config: ""                # [path] robot.yaml; "" = ctr_kinematics' installed one
    jacobian_assumption: frozen_shape   # local StentRobot model
    use_jacobian_topic: true        # use kinematics/jacobian's J while fresh
    jacobian_max_age_s: 0.3         # [s]
    model_period_s: 0.0             # [s] local model re-evaluation (and on each observation); 0 = controller.yaml's
                                    # model_refresh_period, which the closed-loop harness uses too
    backlash_m: [0.2e-3, 0.2e-3, 0.2e-3]   # [m] stage dead band x, y, z (calibrated; 0 disables)
    force_limit_n: 0.015            # [N] ORIENT / ADVANCE (below the ~20 mN puncture force)
    idle_force_limit_n: 0.05        # [N] IDLE: the deliberate poke may exceed force_limit_n
    command_timeout_s: 0.09         # [s] operator command older -> zero motion (stops within 100 ms of silence)
    joint_state_timeout_s: 0.02     # [s] measured_js older -> FAULT
    free_orient_gains: true         # controller.yaml free_orient gains in manual ORIENT, wire free; false = base gains
    max_future_s: 0.05              # [s] inputs stamped further ahead are dropped
    max_input_age_s: 1.0            # [s] observation / force / jacobian older on arrival are dropped
    switch_interval_s: 0.0005       # [s] Python GIL switch interval
