# The over-force scene (issue 19): scene.yaml with the channel blocked 1 mm beyond the hole. Selected by
# `make demo SCENE=blocked` and by ctr_sim.closed_loop.run_procedure(scene_yaml=...) (tests/test_overforce.py).
# An overlay (ctr_sim.world.scene_document): scene.yaml's document with the mappings below merged into it.
# SI units: m, N/m.
#
# Fed on in mode II, the wire's tip meets the obstacle 1 mm along x_T from the hole H and the load on it rises by
# blockage_stiffness per metre of further feed (0.1 mm: 50 mN) until the controller's tip-force hold (15 mN upper
# 95 % bound) stops the feed; the issue asks that the true load stay below 20 mN. The stent cannot reach its
# target (scene.yaml stent.target_depth 1.2 mm) in this scene.
base: scene.yaml
vessel:
  blockage_depth: 1.0e-3       # [m] from the hole H along x_T (absent or null in scene.yaml: no blockage)
  blockage_stiffness: 500.0    # [N/m] penalty stiffness of the obstacle against the wire's tip
