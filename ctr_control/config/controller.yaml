# ctr_control 1 kHz controller core (ctr_control.core.CoreParams).  SI units: s, m, rad, N.
# Joint limits come from ctr_kinematics/config/robot.yaml `joints`.
controller:
  period: 1.0e-3                 # [s] control tick (seed 000 Sec. 6: 1 kHz loop)
  model_refresh_period: 0.05     # [s] forward kinematics + Jacobians re-evaluated at most this often (and per observation:
                                 # 10 Hz); the tube joints move at most 0.1 rad/s and 1 mm/s, 5 mrad and 50 um in a period
  estimator_gain: 0.5            # [-] complementary-filter gain per 10 Hz observation (laws.TipEstimator: why 0.5)
  estimator_history: 0.5         # [s] prediction history kept to blend late observations at their stamp
  correction_enabled: true       # vision tip correction (laws.TipCorrector)
  correction:
    kp: 4.0                      # [1/s]
    ki: 2.0                      # [1/s^2]
    integral_limit: 0.2e-3       # [m] anti-windup bound per axis
    max_speed: 0.5e-3            # [m/s] largest correction speed
  free_orient:                   # ORIENT with the wire free: faster blend and correction (laws.FreeOrientGains); null = off
    force_on: 3.0e-3             # [N] upper force bound at/above which the wire is in contact (base gains)
    force_off: 1.5e-3            # [N] ... and below which, for `hold`, it is free again
    hold: 0.5                    # [s]
    estimator_gain: 0.8          # [-]
    correction:
      kp: 10.0                   # [1/s]
      ki: 20.0                   # [1/s^2]
      integral_limit: 0.2e-3     # [m]
      max_speed: 0.5e-3          # [m/s]
  # in contact (free_orient's detector; needs free_orient), core.py ControllerCore._orient_correction / step:
  contact_orient_correction: pivot  # mode I: pivot (the unloaded model's tip onto the held tip: the straight wire
                                    # turns about the hole) | full (the blended estimate, as when free)
  contact_advance: guided           # mode II entered in contact: guided (the stage holds, the vessel guides the
                                    # tip) | law (seed eqs. 26-27 as when free)
  contact_relief:                # in contact, with pivot / guided: the stage servos the estimated load on the tissue to
                                 # zero within the force limit's band (laws.ContactRelief, laws.contact_relief); null = off
    stiffness: 60.0              # [N/m] lateral load per metre of stage offset at the hole (3 EI / s^3, s = 1.5 mm)
    time_constant: 0.3           # [s]
    max_speed: 0.3e-3            # [m/s]
    max_age: 0.3                 # [s] an older estimate moves nothing (the stage holds)
    band: 0.2e-3                 # [N] dead band beyond the 95 % band (no stage reversals on estimate noise); small,
                                 # since the 95 % band with vision's exit-angle error is itself ~1 mN in the vessel
  contact_orient_feed_gain: 5.0      # [1/s] mode I through the hole (pivot): the feed takes the tip's drift along the
                                     # wire back (core.py); 0 = off.  The stage's pivot and relief slide the wire
                                     # through the hole by up to 0.1 mm in a 30 deg turn
  contact_orient_feed_max_speed: 0.5e-3  # [m/s]
  tissue_clearance: 40.0e-6      # [m] through the hole: a command that would lower the angle tube's end A below this
                                 # height above the tissue surface (taken as the line along x_T through the tip, which
                                 # lies up to its seat's ~20 um deeper) holds the stage and angle tube (core.py); 0 = off.
                                 # From A's centre: with a world that models the angle tube against the tissue, its
                                 # outer radius plus a margin
  advance_line_tolerance: 30.0e-6  # [m] mode II guided with the relief: the relieved wire runs straight from A through the
                                   # hole, its tip L beyond it L h / d off the x_T line (A at h above it, d behind the
                                   # hole); the stage backs off along -x_T until that is within this (core.py); 0 = off
  advance_line_gain: 5.0           # [1/s] on the distance A lacks behind the hole
  advance_line_max_speed: 0.3e-3   # [m/s] below the feed's 0.4 mm/s, so the wire still goes in
  advance_line_max_travel: 1.0e-3  # [m] back-off per ADVANCE stretch at most (the microscope's 12.8 mm view, the stage's
                                   # range); beyond it the tip leaves the line again at the smaller slope h / d
  compensation: identity         # seed eq. 28: identity | seed_eq28 (diag(0.75, 1, 1) on the stage) | 3x3 list
  auto_orient_gain: 1.0          # [1/s]
  auto_orient_max_rate: 0.05     # [rad/s]
  auto_orient_tolerance: 0.0087  # [rad] (0.5 deg) stop when |theta_L2 - target| <= this
  parallel_tolerance: 0.0349     # [rad] (2 deg) ADVANCE refused beyond this
  observation_max_age: 0.3       # [s] ORIENT / ADVANCE need an observation this fresh
  observation_moves_with_stage: true    # GuideWireObservation is in frame O, placed by vision at the stage ENCODER
                                        # position at the image stamp: world tip = encoder(t_image) + tip (core.py)
  angle_row_length: 5.0e-3       # [m] scales the angle row of the mode I matrix for the conditioning test
  supervisor:
    command_timeout: 0.100       # [s] operator command older -> zero motion
    observation_timeout_advance: 0.300   # [s] observation older in ADVANCE -> hold
    joint_state_timeout: 0.020   # [s] measured_js older -> FAULT
    force_limit: 0.015           # [N] ORIENT/ADVANCE: upper 95 % bound of |F| at/above -> hold (vessel puncture ~20 mN, seed Sec. 5)
    idle_force_limit: 0.050      # [N] IDLE: the deliberate stage poke must exceed the puncture force; this only stops a runaway poke
    force_z: 1.645               # [-] one-sided 95 %
    force_release: 0.8           # [-] hold released when the bound < force_release * force_limit
    force_sensing_timeout: 0.75  # [s] no known force (measured_cf) for this long -> hold (ctr_control.supervisor)
    min_singular_value: 1.0e-3   # [-] of the dimensionless mode matrix
    max_condition: 1.0e+4        # [-]
    workspace_min: [-10.0e-3, -10.0e-3, -10.0e-3]   # [m] tip box in W0
    workspace_max: [20.0e-3, 20.0e-3, 10.0e-3]
  feed_force:                    # the guide wire's axial load from its actuator's effort joins the tip-force hold
                                 # (ctr_control.supervisor.FeedForceModel); null = off.  The actuator's calibration:
                                 # here the simulated driver's guide_wire axis (ctr_sim/config/driver.yaml, default)
    mass: 0.1                    # [kg] motor + screw + carriage
    damping: 5.0                 # [N s/m] viscous friction
    std: 0.5e-3                  # [N] the estimate's standard deviation (effort / velocity noise, model error)
    max_gap: 1.5e-3              # [s] two measured_js samples further apart give no estimate
    latency: 0.03                # [s] how late the effort shows a load (simulation: the world's 100 Hz update and
                                 # its delivery to the driver, 10-30 ms on a loaded 2-core machine)
    rate_window: 0.02            # [s] the load's rate over this window sizes the stopping margin
  backlash:                      # stage dead-band model and take-up (ctr_control.backlash); widths 0 disable
    widths: [0.2e-3, 0.2e-3, 0.2e-3]   # [m] total dead band per stage axis x, y, z (seed Sec. 6.1: up to 0.2 mm; calibrate)
    takeup_speed: 1.0e-3         # [m/s] motor speed while crossing the dead band (stage max 2 mm/s)
    takeup_acceleration: 10.0e-3 # [m/s^2] (stage max 20 mm/s^2)
    reverse_speed: 20.0e-6       # [m/s] smaller reversal demands do not start a take-up (that axis is held instead)
    tolerance: 0.2e-6            # [m] engaged when within this of the end of the dead band
