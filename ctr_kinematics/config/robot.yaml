# ctr-stent robot description: the one file every package reads (docs/architecture.md "Robot model").
# SI units throughout: metres, radians, pascals, newtons, seconds.
# Defaults from Wei & Simaan 2012 (seed 000) Sec. 2.2, 5 and 6.
robot:
  # Support tube: straight, fixed to the stage; frame O sits at its tip.
  support_tube_outer_diameter: 0.9e-3        # [m]
  # Precurved angle-adjustment tube (portion I), NiTi, circular precurvature.
  angle_tube_outer_diameter: 0.55e-3         # [m] seed Sec. 2.2
  angle_tube_inner_diameter: 0.25e-3         # [m] seed Sec. 2.2
  angle_tube_radius: 9.5493e-3               # r_I [m]: theta_L1 = l_I / r_I reaches 30 deg at 5 mm extension
  # Stent-pushing tube and the stent (mock-up stent cut from the same tube, seed Sec. 6.2).
  stent_pusher_outer_diameter: 0.2e-3        # [m]
  stent_pusher_inner_diameter: 0.1e-3        # [m]
  stent_length: 1.0e-3                       # [m]
  # Guide wire (portion II), NiTi.
  wire_diameter: 0.07e-3                     # [m] seed Sec. 2.2
  wire_youngs_modulus: 57.85e+9              # [Pa] seed Sec. 5; I = pi d^4 / 64 = 1.18e-18 m^4
  wire_free_length: 5.0e-3                   # [m] default l_II (seed Sec. 5 and 6.2)
  exit_angle_offset: 0.0                     # [rad] calibrated bias of the wire exit angle vs the tube tip (seed eq. 28)

# Joint limits (sensor_msgs/JointState names). Positions [m], velocities [m/s], accelerations [m/s^2].
joints:
  stage_x:      {min: -10.0e-3, max: 10.0e-3, max_velocity: 2.0e-3, max_acceleration: 20.0e-3}
  stage_y:      {min: -10.0e-3, max: 10.0e-3, max_velocity: 2.0e-3, max_acceleration: 20.0e-3}
  stage_z:      {min: -10.0e-3, max: 10.0e-3, max_velocity: 2.0e-3, max_acceleration: 20.0e-3}
  angle_tube:   {min: 0.0,      max: 7.5e-3,  max_velocity: 1.0e-3, max_acceleration: 10.0e-3}  # 45 deg of tube: the bore clearance costs the wire 3-6 deg (seed eq. 28; the rod world), so the wire reaches 40 deg, the steepest vessel the Monte Carlo draws
  stent_pusher: {min: 0.0,      max: 12.0e-3, max_velocity: 1.0e-3, max_acceleration: 10.0e-3}  # reaches 4.5 mm beyond the angle tube at its 7.5 mm
  guide_wire:   {min: 0.5e-3,   max: 12.0e-3, max_velocity: 1.0e-3, max_acceleration: 10.0e-3}
