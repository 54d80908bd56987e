"""ctr_sim.rod_world (the independent world) against closed forms and physical laws: the bore's geometric tilt
limit, the weighted cantilever, the friction cone, the hole's friction, the channel's walls and seed 004's viscous
friction, and the scene's selection of the model."""

import dataclasses
import math

import numpy as np
import pytest

from ctr_common.config import config_file
from ctr_kinematics.stent_robot import StentRobot
from ctr_sim.rod_world import RodParams, RodWorld
from ctr_sim.world import PUNCTURED, Scene, World, default_scene_path, make_world, scene_document

ROBOT = StentRobot.from_yaml(config_file("ctr_kinematics", "robot.yaml"))
HOME = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, angle_tube=0.0, stent_pusher=0.0, guide_wire=1.5e-3)


def scene(**rod):
    """scene.yaml on the rod world, its rod section's fields replaced (no weight, no stiffness error, no
    precurvature unless asked)."""
    sc = Scene.from_yaml(default_scene_path())
    base = dict(stiffness_error=0.0, precurvature=0.0, wire_density=0.0)
    base.update(rod)
    return dataclasses.replace(sc, model="rod", rod=RodParams(**base))


def far(sc):
    """The scene with the tissue 50 mm below: the wire is free."""
    return dataclasses.replace(sc, surface_point=np.array([0.0, -50e-3]), vessel_entry=np.array([0.0, -50e-3]))


def test_scene_model_selects_the_world_and_bad_values_are_errors(tmp_path):
    assert type(make_world(ROBOT, default_scene_path())) is World
    assert isinstance(make_world(ROBOT, config_file("ctr_sim", "scene_rod.yaml")), RodWorld)
    doc = scene_document(default_scene_path())
    with pytest.raises(ValueError, match="model"):
        Scene.from_dict(dict(doc, model="fem"))
    with pytest.raises(ValueError, match="unknown key"):
        Scene.from_dict(dict(doc, rod={"stifness_error": 0.1}))
    with pytest.raises(ValueError, match="stiffness_error"):
        Scene.from_dict(dict(doc, rod={"stiffness_error": 0.9}))
    with pytest.raises(ValueError, match="gravity"):
        Scene.from_dict(dict(doc, rod={"gravity": [0.0, -9.81, 1.0]}))


@pytest.mark.parametrize("l1", [2e-3, 5e-3])
def test_bore_clearance_tilts_the_wire_within_the_geometric_limit(l1):
    """A straight inner pair in a bore of radius r and diametral clearance c can lean against the bore tangent by
    at most acos(1 - c / r) (a chord touching the outer wall at both ends); with no clearance it follows the bore."""
    th1 = l1 / ROBOT.angle_tube_radius
    q = dict(HOME, angle_tube=l1)
    sc = far(scene())
    deficit = th1 - RodWorld(ROBOT, sc).update(q).exit_angle
    limit = math.acos(1.0 - sc.bore_clearance / ROBOT.angle_tube_radius)
    assert 0.3 * limit < deficit <= limit * 1.02
    tight = dataclasses.replace(sc, bore_clearance=0.0)
    assert abs(th1 - RodWorld(ROBOT, tight).update(q).exit_angle) < math.radians(0.5)


def test_free_wire_sags_under_its_weight_as_the_uniformly_loaded_cantilever():
    sc = far(scene(wire_density=6450.0, gravity=(0.0, -9.81), stiffness_error=0.05, wire_segments=40))
    q = dict(HOME, guide_wire=8e-3)
    st = RodWorld(ROBOT, sc).update(q)
    w = 6450.0 * math.pi * (70e-6) ** 2 / 4 * 9.81                      # [N/m]
    expected = -w * (8e-3) ** 4 / (8 * ROBOT.wire_EI * 1.05)
    assert st.tip[1] == pytest.approx(expected, rel=5e-3)
    assert not st.in_contact and np.allclose(st.tip_force, 0.0)


def _press(world, depths, l1=1e-3):
    """Lower the stage by each depth [m] (stage_y = -depth) at angle tube l1: the states."""
    return [world.update(dict(HOME, angle_tube=l1, stage_y=-d), t=0.01 * k) for k, d in enumerate(depths)]


def test_surface_friction_stays_in_its_cone_and_holds_the_tip_while_it_sticks():
    sc = dataclasses.replace(scene(), puncture_force=1.0,            # no puncture in this test
                             vessel_entry=np.array([20e-3, 0.0]))
    w = RodWorld(ROBOT, sc)
    states = _press(w, np.linspace(0.0, 0.25e-3, 26))
    touching = [s for s in states if s.in_contact]
    assert len(touching) > 5
    for s in touching:
        # the tissue's load: N along the normal, |T| <= mu N (+ the stick spring's resolution)
        assert s.normal_force > 0.0
        assert abs(s.friction_force) <= sc.friction * s.normal_force * (1 + 1e-3) + 1e-9   # passes agree to 1e-4
    # held still, the tip stays where it is (an anchored stick, not a regularised friction that creeps), and
    # lifting the stage a little unloads it while it sticks
    q = dict(HOME, angle_tube=1e-3, stage_y=-0.25e-3)
    held = [w.update(q, t=1.0 + 0.01 * k).tip for k in range(20)]
    assert np.max(np.abs(np.array(held) - held[0])) < 1e-12
    before = w.update(q, t=1.9)
    lifted = [w.update(dict(q, stage_y=-0.25e-3 + d), t=2.0 + 0.01 * k) for k, d in enumerate([1e-6, 2e-6])]
    assert all(s.in_contact and not s.slipping for s in lifted)
    # static friction: the tangential load turns round while the tip stays (to the stick spring's 1/k_t)
    assert before.friction_force < 0.0 < lifted[-1].friction_force
    moved = lifted[-1].tip + lifted[-1].origin_in_world[:2] - (before.tip + before.origin_in_world[:2])
    assert abs(float(moved @ np.array([-sc.surface_normal[1], sc.surface_normal[0]]))) <= \
        sc.friction * lifted[-1].normal_force / w.rp.friction_stiffness * 2
    # frictionless: the tangential load vanishes
    w0 = RodWorld(ROBOT, dataclasses.replace(sc, friction=0.0))
    for s in _press(w0, np.linspace(0.0, 0.25e-3, 26)):
        assert abs(s.friction_force) <= 1e-9


def _punctured_world(sc):
    """Poke the default scene's entry until the puncture; returns the world and the stage depth reached."""
    w = RodWorld(ROBOT, sc)
    for k, d in enumerate(np.linspace(0.0, 1.0e-3, 201)):
        st = w.update(dict(HOME, stage_y=-d), t=0.01 * k)
        if st.punctured:
            return w, d, 0.01 * k
    pytest.fail("no puncture within a 1 mm poke")


def test_puncture_at_the_threshold_then_the_wire_goes_through_the_hole_into_the_channel():
    sc = scene()
    w, depth, t = _punctured_world(sc)
    assert w.mode == PUNCTURED
    x_t, nrm = sc.vessel_direction, sc.surface_normal
    hole_w = w._hole
    assert abs((hole_w - sc.surface_point) @ nrm) < 1e-9                     # on the surface
    assert abs((hole_w - sc.vessel_entry) @ x_t) <= 0.5 * sc.vessel_diameter  # within the entry
    for k, l2 in enumerate(np.linspace(1.5e-3, 4.0e-3, 60)):
        st = w.update(dict(HOME, stage_y=-depth, guide_wire=l2), t=t + 0.02 * (k + 1))
    assert st.punctured and w.wire_depth > 1.5e-3
    tip_w = st.tip + st.origin_in_world[:2]
    slack = 5e-3 / w.rp.contact_stiffness    # a wall's penetration under a few mN
    assert -sc.vessel_diameter - slack <= (tip_w - hole_w) @ nrm <= slack   # inside the channel's walls
    assert (tip_w - hole_w) @ x_t > 0.0


def test_hole_friction_bounds_the_load_along_the_wire_at_the_hole():
    sc = scene(hole_friction=0.3)
    w, depth, t = _punctured_world(sc)
    for k, l2 in enumerate(np.linspace(1.5e-3, 3.0e-3, 30)):
        st = w.update(dict(HOME, stage_y=-depth, guide_wire=l2), t=t + 0.02 * (k + 1))
        j = int(np.searchsorted(np.linspace(0.0, l2, w.rp.wire_segments + 1), st.beam_length)) - 1
        seg = st.centerline[min(max(j, 0), len(st.centerline) - 2) + 1] - st.centerline[max(j, 0)]
        tangent = seg / np.hypot(*seg)
        f = w.last_loads["hole"].sum(axis=0)
        f_t = abs(f @ tangent)
        f_n = float(np.hypot(*(f - (f @ tangent) * tangent)))
        assert f_t <= 0.3 * f_n + 2.5e-5    # + the slip's tolerance (1e-9 m x the pin's stiffness 2e4 N/m)
    assert w.wire_depth > 0.5e-3       # and the wire did slide through it


def test_channel_friction_is_seed_004_viscous_friction_of_the_inserted_length():
    """Feeding at v through a frictionless hole into the channel: the channel's load along x_T is v_f v l_in (seed
    004 eq. 5, friction density v_f v over the inserted length) within the discretisation of l_in."""
    sc = dataclasses.replace(scene(hole_friction=0.0, wire_segments=40), friction=0.0)
    w, depth, t = _punctured_world(sc)
    v, dt = 0.5e-3, 0.01
    l2 = 1.5e-3
    for k in range(300):
        l2 += v * dt
        w.update(dict(HOME, stage_y=-depth, guide_wire=l2), t=t + dt * (k + 1))
    l_in = w.wire_depth
    assert l_in > 1.0e-3
    axial = float(w.last_loads["channel_friction"].sum(axis=0) @ sc.vessel_direction)
    assert axial == pytest.approx(-sc.vessel_friction * v * l_in, rel=0.1)


def test_blockage_stops_the_tip_at_its_wall():
    """The tip meets the obstacle 0.6 mm into the channel and presses it by its load / k_b (fed further, the wire
    buckles in the channel instead: the physics World's straight inserted wire cannot show)."""
    sc = dataclasses.replace(scene(hole_friction=0.0), blockage_depth=0.6e-3)
    w, depth, t = _punctured_world(sc)
    for k, l2 in enumerate(np.linspace(1.5e-3, 2.25e-3, 30)):
        st = w.update(dict(HOME, stage_y=-depth, guide_wire=l2), t=t + 0.02 * (k + 1))
    tip_w = st.tip + st.origin_in_world[:2]
    along = float((tip_w - w._hole) @ sc.vessel_direction)
    on_tip = float(np.hypot(*w.last_loads["blockage"][-1]))
    assert st.blockage_force >= on_tip > 0.0
    assert along == pytest.approx(0.6e-3 + on_tip / sc.blockage_stiffness, abs=1e-8)
