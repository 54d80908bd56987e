# Tissue scene of the simulator (ctr_sim.world.Scene, ctr_sim.closed_loop). Frame W = stage frame (docs/architecture.md); at
# stage (0, 0, 0) frame O (support-tube tip) coincides with W. Planar model: points and directions in the x-y
# (image) plane. SI units: m, N, N s/m^2.
#
# Physical consistency of the poke (why the procedure pokes with a SHORT wire into an AGAR phantom):
# * The guide wire (70 um NiTi, EI = 6.8e-8 N m^2) is a cantilever of free length l_II beyond the angle tube. Its
#   Euler buckling load is pi^2 EI / (4 l_II^2): 6.7 mN at the default 5 mm, so a 5 mm wire can never push the
#   ~20 mN that seed 000 Sec. 5 quotes for puncturing a retinal vessel wall; in this model it bends and its tip
#   slides along the surface at a few mN (ctr_sim.world). At l_II = 1.5 mm the buckling load is 75 mN
#   and the lateral tip stiffness 3 EI / l^3 = 60 N/m: the stage poke builds 10-20 mN within 0.2-0.5 mm.
#   The procedure (demo_joystick.yaml) therefore starts with the wire retracted to 1.5 mm (procedure.initial_joints)
#   and feeds it into the vessel afterwards in mode II, as a surgeon would.
# * Seed 000 Sec. 6.2 delivered the stent into a mock-up channel in an AGAR phantom, not into a retinal vessel.
#   The puncture threshold is therefore the phantom's, 10 mN (assumed: soft agar membrane over the channel), below
#   the controller's tip-force hold (ctr_control supervisor force_limit 15 mN upper 95 % bound) so that the poke
#   can puncture at all. For a retinal vessel set force_threshold to 0.020 (seed 000 Sec. 5) AND raise the
#   controller's force limit in IDLE poking above it (the hold as it stands would stop the poke at 15 mN).
surface:                       # agar surface above the vessel: a line through `point` with outward unit `normal`
  point: [1.6e-3, -0.3e-3, 0.0]
  normal: [-0.5, 0.8660254037844386, 0.0]   # surface inclined 30 deg: the wire (along x_O) meets it tip first
  friction: 0.3                # Coulomb coefficient, wire tip on agar (assumed)
puncture:
  force_threshold: 0.010       # [N] normal force that punctures the phantom's channel wall (agar, see above;
                               # retinal vessel wall ~0.020 N, seed 000 Sec. 5)
vessel:                        # mock-up channel in agar (seed 000 Sec. 6.2)
  entry: [1.6e-3, -0.3e-3, 0.0]  # where the channel's top wall meets the surface (frame W)
  direction: [0.8660254037844386, 0.5, 0.0]  # x_T, along the surface (30 deg: the wire must be turned by 30 deg)
  diameter: 1.0e-3             # [m] seed Sec. 6.2
  depth: 0.5e-3                # [m] channel axis below the surface (for the renderer)
  friction_coefficient: 123.9  # v_f [N s/m^2], seed 004 tissue A (agar-like phantom)
  blockage_depth: null         # [m] an obstacle across the channel this far from the hole along x_T; null: none
                               # (scene_blocked.yaml: 1 mm, the over-force scene)
  blockage_stiffness: 500.0    # [N/m] the obstacle's penalty stiffness against the wire's tip (ctr_sim.world)
bore:                          # exit-angle deficit (seed 000 Sec. 6.1, eq. 28 discussion)
  inner_diameter: 0.25e-3      # angle-tube ID (robot.yaml angle_tube_inner_diameter)
  inner_pair_diameter: 0.2e-3  # stent-pusher OD (robot.yaml stent_pusher_outer_diameter)
  deficit_gain: 0.5            # fraction of the largest tilt acos(1 - c / r_I) that the wire really loses
stent:
  length: 1.0e-3               # [m] robot.yaml stent_length
  initial_position: 0.5e-3     # [m] proximal end's distance from A along the wire at the first update
  target_depth: 1.2e-3         # [m] delivery target: proximal end this far from the hole H along x_T
  target_tolerance: 0.3e-3     # [m] accepted |depth - target_depth|
# The procedure's start (read by ctr_sim.closed_loop; the ROS driver node should start from the same joints):
procedure:
  initial_joints: {stage_x: 0.0, stage_y: 0.0, stage_z: 0.0, angle_tube: 0.0, stent_pusher: 0.0,
                   guide_wire: 1.5e-3}   # [m] wire retracted to 1.5 mm for the poke (see above)
  camera_origin_px: [360.0, 200.0]      # [px] where W's origin appears: the whole procedure stays in view
