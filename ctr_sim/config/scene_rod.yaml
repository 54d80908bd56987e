# The default scene on the independent world (ctr_sim.rod_world): the discretised rod with the bore's clearance,
# the wire's stiffness error, precurvature and weight, friction at the hole and a channel of finite width.
base: scene.yaml
model: rod
rod:
  wire_segments: 30            # segments of the free wire
  bore_segment_length: 0.5e-3  # [m] mean segment of the inner pair in the bore (graded: short at its exit)
  inner_pair_EI: 4.3e-6        # [N m^2] stent pusher (NiTi, OD 0.2 / ID 0.1 mm) with the wire in it
  stiffness_error: 0.03        # the wire's EI 3 % above robot.yaml's
  precurvature: 3.0            # [1/m] the wire's residual curvature (radius 0.33 m)
  wire_density: 6450.0         # [kg/m^3] NiTi
  gravity: [0.0, -9.81, 0.0]   # [m/s^2] frame W
  contact_stiffness: 2.0e4     # [N/m] surface, channel walls, the hole
  bore_stiffness: 1.0e8        # [N/m] the bore's wall against the inner pair
  friction_stiffness: 2.0e4    # [N/m] stick spring of Coulomb friction
  hole_friction: 0.2           # Coulomb coefficient of the wire sliding through the hole
