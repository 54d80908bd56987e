# Defaults of ctr_force's force_node (ctr_force/force_node.py; the pipeline's parameters: ctr_force/pipeline.py). SI units: metres, radians, seconds.
# The values are the node's declared defaults to the last digit (ctr_force/test/test_pipeline.py checks it): the suite
# passes only suite.yaml to the node, and ctr_sim.closed_loop reads this file, so both must give the same floats.
force_node:
  ros__parameters:
    joints_topic: measured_js       # or the simulated driver's 100 Hz measured_js/throttled
    worker_realtime_priority: 0     # SCHED_FIFO priority of the processing thread (suite.yaml: 5); 0 = normal
    robot_yaml: ""                  # '' = share/ctr_kinematics/config/robot.yaml (wire EI = E pi d^4 / 64)
    noise_centerline_m: 5.0e-6      # [m] std per centreline point (1/4 px at 20 um/px)
    noise_tip_angle_rad: 0.008726646259971648  # [rad] 0.5 deg
    noise_tip_m: 10.0e-6            # [m] 1/2 px at 20 um/px
    prior: n_interval               # none | n_interval | contact (default: seed 000 Sec. 5's interval)
    n_min: 0.5773502691896257       # tan 30 deg
    n_max: 1.7320508075688767       # tan 60 deg
    surface_normal_x: 0.0           # contact prior: tissue surface normal in frame O, from the surface to the wire
    surface_normal_y: -1.0
    friction_coefficient: 0.3
    prior_nodes: 17                 # posterior quadrature nodes (~0.7 ms CPU each per observation)
    contact_sigma: 3.0              # no contact when |F_normal| < 3 std
    prior_in_vessel: ""             # '' = prior in every mode; hole = in ORIENT/ADVANCE (controller/state) the cone
                                    # about the wire's normal at its tip (the hole's transverse load)
    hole_friction: 0.1              # hole prior: friction coefficient of the hole's load
    free_clamp: "off"               # off | fallback | always: vision's exit angle (the clamp) as uncertain
    through_hole: "off"             # off | fallback | every_frame: in ORIENT/ADVANCE, the wire loaded at the hole
                                    # H with its inserted part straight beyond it (ctr_force.hole_fit)
    exit_angle_std_rad: 0.017453292519943295  # [rad] 1 deg: std of vision's exit angle (free clamp prior)
    vessel_exit_angle_std_rad: 0.005235987755982988  # [rad] 0.3 deg: std of vision's exit angle in ORIENT/ADVANCE, added to
                                    # the through-hole fit's covariance (0 = left out)
    inserted_length_std_m: 40.0e-6  # [m] through-hole fit: std of vision's inserted length when it saw the hole
    unseen_inserted_std_m: 0.2e-3   # [m] through-hole fit: l_in's prior std when vision saw no hole, nothing tracked
    track_growth: 0.1               # through-hole fit: the tracked l_in's std grows by this fraction of the feed
    track_floor_m: 20.0e-6          # [m] through-hole fit: the tracked l_in's smallest std
    track_reset: 8                  # through-hole fit: frames in a row off the track before vision's l_in is taken
    warm_start: true                # start from the previous valid estimate
    exit_track_gate_rad: 0.015      # [rad] in ORIENT/ADVANCE: a frame whose exit angle lies further than this from what
                                    # the angle tube's encoder allows gives no estimate (ExitAngleTrack); 0 = off
    exit_track_gain: 0.25           # ExitAngleTrack: the share of an accepted frame's departure from the track taken
    exit_track_reacquire: 5         # ExitAngleTrack: frames in a row off the track, alike, before vision's is taken
    max_observation_age_s: 0.5      # [s]
    max_joint_age_s: 0.5            # [s]
    joint_max_gap_s: 0.5            # [s] largest gap between an observation stamp and the l_II used
