# Parameters of the whole suite (ROS 2 params-file format), one section per node name of ctr_sim.bringup.
# `ctr-run ctr_sim bringup` and `ros2 launch ctr_sim stent_sim.launch.py` pass this file to every node.
# Only what must agree between nodes or differs from a node's defaults is set here; every node's full list of
# parameters with units is in share/<package>/config/<node>.yaml. SI units: m, rad, s, Hz, N.

ctr_driver:
  ros__parameters:
    # The two 1 kHz processes run their compiled taker and publisher threads under SCHED_FIFO too, below the
    # tick (realtime_priority - 5): a DDS call they make is never preempted by the normal nodes (docs/timing.md)
    realtime_executor: true
    # The compiled threads and the DDS threads of the two 1 kHz processes on one CPU: their messages to each other
    # (servo_jv, measured_js, 1 kHz each way) then wake the reader without an inter-processor interrupt
    # (ctr_common.deadline.pin_other_threads; docs/timing.md).  The executor thread runs anywhere.
    realtime_cpu: 1
    # measured_js and sim/true_js also into shared-memory record taps (ctr_common.tap), which the demo's recorder
    # reads instead of subscribing: one DDS reader fewer on each stream
    record_tap: true
    timeout_s: 0.05              # [s] servo_jv silence -> every axis decelerates and holds
    # [Hz] sim/true_js (the simulator's hidden truth) and the 10 Hz nodes' decimated measured_js/throttled: every
    # message of theirs costs the driver a send per reader (the 1 kHz streams' cost, docs/timing.md)
    true_js_rate_hz: 100.0
    throttled_rate_hz: 50.0
    initial_guide_wire_m: 1.5e-3 # [m] scene.yaml `procedure`: the wire retracted for the poke (a 5 mm wire buckles
                                 #     at ~6.7 mN, below the phantom's puncture force)

ctr_microscope:
  ros__parameters:
    frame_rate_hz: 10.0          # [Hz] seed 000 Sec. 6.1: 10 Hz microscope
    world_rate_hz: 100.0         # [Hz] world model and sim/ground_truth
    worker_realtime_priority: 5  # the render thread under SCHED_FIFO 5, as vision's worker (see ctr_vision)
    # The camera's calibration: the vision node must use the same numbers.
    pixel_size_m: 20.0e-6
    origin_u_px: 360.0           # scene.yaml `procedure`: the whole procedure stays in view
    origin_v_px: 200.0
    rotation_rad: 0.0
    seed: 0

ctr_vision:
  ros__parameters:
    joints_topic: measured_js/throttled   # the driver's 100 Hz copy (only the controller needs 1 kHz; README)
    # The segmentation thread under SCHED_FIFO 5, below every 1 kHz thread (10-20): on the force limit's path, it
    # waits for no normal-priority thread (recorder, monitor, executors); ~5 % of a core (docs/timing.md)
    worker_realtime_priority: 5
    rate_hz: 0.0                 # [Hz] every frame on arrival: the camera sets the rate (seed 000: 10 Hz)
    pixel_size_m: 20.0e-6        # = the microscope's calibration above
    origin_u_px: 360.0
    origin_v_px: 200.0
    rotation_rad: 0.0
    # in modes I and II the tip is through the hole, which loads the wire across it: no axial load in the shape
    # fit (ctr_vision/segment.py step 7; exit angle within 0.5 deg where the full model was up to 4.9 deg off)
    load_in_vessel: transverse

ctr_kinematics:
  ros__parameters:
    joints_topic: measured_js/throttled
    assumption: frozen_shape     # the seed's Jacobian assumption (eq. 20 corrected)

ctr_force:
  ros__parameters:
    joints_topic: measured_js/throttled
    worker_realtime_priority: 5  # the fit's thread, as vision's
    # The tissue surface is known in this scene (share/ctr_sim/config/scene.yaml): contact prior with the
    # friction cone around its outward normal (frame O axes = world axes).
    prior: contact
    surface_normal_x: -0.5
    surface_normal_y: 0.8660254037844386
    friction_coefficient: 0.3
    # In ORIENT/ADVANCE the tip is in the hole (the procedure punctures first): the hole's transverse load
    # (ctr_force/pipeline.py): the hole, not the tissue surface, loads the wire there, and the surface cone's
    # direction biases |F| high
    prior_in_vessel: hole
    hole_friction: 0.1
    # vision's exit angle is off by up to ~2 deg late in the mode I turn (the wire nearly straight): when the shape
    # has no tip-load explanation with the clamp fixed, fit the clamp's turn too (ctr_force/pipeline.py,
    # estimate_force_free_clamp; ~30-50 ms per such frame)
    free_clamp: fallback
    # in ORIENT/ADVANCE the wire is loaded at the hole H and lies straight beyond it: the through-hole fit
    # (ctr_force.hole_fit, one Gauss-Newton fit with the inserted length among its parameters) on every frame;
    # the tip-loaded whole wire explains a wire fed on too, with a load along its straight part, and reads the
    # hole's load 50-80 % low
    through_hole: every_frame
    prior_nodes: 9               # quadrature nodes of the prior's posterior (CPU at 10 Hz)
    # vessel_exit_angle_std_rad is the node's default (0.3 deg, force_node.yaml): the through-hole fit takes vision's
    # exit angle (the clamp) as exact, and that angle is its largest error in the vessel, so its share goes into the
    # published covariance; without it the 95 % band the force limit acts on is too narrow to hold the true load.
    # The wider band changes the relief and the holds, and so how far ADVANCE feeds the wire: the demo's retract
    # therefore pulls until the tip is out of the hole (demo_joystick.yaml wire_retract, until: wire_out_of_vessel)

ctr_controller:
  ros__parameters:
    realtime_executor: true      # see ctr_driver
    record_tap: true             # servo_jv into a record tap too (see ctr_driver)
    realtime_cpu: 1              # the driver's CPU (see ctr_driver)
    rate_hz: 1000.0              # [Hz] seed 000 Sec. 6.1: 1 kHz loop
    # KNOWN GAP: the specified watchdog is 20 ms (the node's default, tested). With the whole Python suite on
    # this project's 2-core machines measured_js sometimes reaches the controller 20-25 ms late, which latched a
    # FAULT within seconds of every demo; the simulated suite runs with 50 ms until that latency is fixed.
    joint_state_timeout_s: 0.05

ctr_teleop:
  ros__parameters:
    rate_hz: 50.0                # [Hz] operator/command
    # no vessel_direction here: x_T is the operator's input (seed 000 Sec. 4.2, read off the image), given by the
    # joystick script's operator step or by a line dragged on the console; until then the controller refuses
    # auto-orient and ADVANCE

ctr_joystick:
  ros__parameters:
    start_delay_s: 1.0           # [s] let every subscriber match before the script starts
    # the microscope's calibration above: the script's operator draws its line along the vessel on that view
    pixel_size_m: 20.0e-6
    origin_u_px: 360.0
    origin_v_px: 200.0
    rotation_rad: 0.0
    exit_when_done: true         # the demo ends when the script does
    # the scripted operator watches controller/state (ctr_sim.joystick_script.WatchfulPlayer): the script waits
    # while the controller holds for lost force sensing or a stale observation (a time-based poke held for
    # seconds ended before it punctured), and a FAULT is reset and the script's mode entered again
    watch_controller: true
    recover_from_fault: true
    confirm_modes: true          # a refused mode request (ADVANCE before the wire is parallel) is pressed again
    # [s] the script never waits longer in all. The demo's budget is 3 min: ~46 s of script, ~10 s to start, ~20 s
    # to analyse. On saturated cores the holds (stale observations, FAULTs) can take most of that; a script that
    # then played on blindly would cut the retract short and raise the stage with the wire in the vessel, so the
    # operator gives up instead when the budget is spent (give_up, joystick_node.yaml): everything released.
    max_pause_s: 80.0

ctr_console:
  ros__parameters:
    # the operator's web console (ctr_console; `make demo CONSOLE=1`): the microscope's calibration above, so that
    # the overlay and a line dragged along the vessel are in frame O
    joints_topic: measured_js/throttled
    pixel_size_m: 20.0e-6
    origin_u_px: 360.0
    origin_v_px: 200.0
    rotation_rad: 0.0
