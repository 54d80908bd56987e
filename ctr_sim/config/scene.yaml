# Tissue scene of the simulator (ctr_sim.world.Scene). Frame W = stage frame (DESIGN.md); at stage (0, 0, 0)
# frame O (support-tube tip) coincides with W. Planar model: points and directions in the x-y (image) plane.
# SI units: m, N, N s/m^2.
surface:                       # agar surface above the vessel: a line through `point` with outward unit `normal`
  point: [5.0e-3, -0.3e-3, 0.0]
  normal: [-0.5, 0.8660254037844386, 0.0]   # surface inclined 30 deg: the wire meets it tip first
  friction: 0.3                # Coulomb coefficient, wire tip on agar (assumed)
puncture:
  force_threshold: 0.020       # [N] normal force that punctures the vessel wall (seed 000 Sec. 5: ~20 mN)
vessel:                        # mock-up channel in agar (seed 000 Sec. 6.2)
  entry: [5.0e-3, -0.3e-3, 0.0]  # where the channel's top wall meets the surface (frame W)
  direction: [0.8660254037844386, 0.5, 0.0]  # x_T, along the surface
  diameter: 1.0e-3             # [m] seed Sec. 6.2
  depth: 0.5e-3                # [m] channel axis below the surface (for the renderer)
  friction_coefficient: 123.9  # v_f [N s/m^2], seed 004 tissue A (agar-like phantom)
bore:                          # exit-angle deficit (seed 000 Sec. 6.1, eq. 28 discussion)
  inner_diameter: 0.25e-3      # angle-tube ID (robot.yaml angle_tube_inner_diameter)
  inner_pair_diameter: 0.2e-3  # stent-pusher OD (robot.yaml stent_pusher_outer_diameter)
  deficit_gain: 0.5            # fraction of the largest tilt acos(1 - c / r_I) that the wire really loses
stent:
  length: 1.0e-3               # [m] robot.yaml stent_length
  initial_position: 0.5e-3     # [m] proximal end's distance from A along the wire at the first update
