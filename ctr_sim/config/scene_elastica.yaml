# The default tissue scene on the elastica World (ctr_sim.world): the wire is the closed-form cantilever the
# estimators also fit, loaded at its tip only (`make demo SCENE=elastica`). scene_rod.yaml is the independent world.
base: scene.yaml
model: elastica
