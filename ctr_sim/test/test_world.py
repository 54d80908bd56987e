"""Tests of ctr_sim.world: the contact equilibrium against an INDEPENDENT elastica solve (scipy solve_bvp of
EI theta' = M with the reported tip force, written here), contact consistency (tip on the surface, Coulomb cone),
the puncture threshold, the straight unloaded wire, the stent never pulled."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_bvp

from ctr_sim.world import Scene, World, default_scene_path

EI = 57.85e9 * math.pi * (0.07e-3) ** 4 / 64
ROBOT = SimpleNamespace(angle_tube_radius=9.5493e-3, wire_EI=EI)
HOME = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, angle_tube=0.0, stent_pusher=0.0, guide_wire=5e-3)


def scene(**changes):
    """scene.yaml with the tissue placed for a 5 mm wire at HOME (the file places it for the demo's 1.5 mm poke):
    surface and vessel entry 0.3 mm below the free tip's x, puncture at the seed's retinal 20 mN."""
    with open(default_scene_path()) as fh:
        doc = yaml.safe_load(fh)
    doc["surface"]["point"] = [5.0e-3, -0.3e-3, 0.0]
    doc["vessel"]["entry"] = [5.0e-3, -0.3e-3, 0.0]
    doc["puncture"]["force_threshold"] = 0.020
    for key, value in changes.items():
        section, field = key.split("__")
        doc[section][field] = value
    return Scene.from_dict(doc)


def elastica(A, theta0, L, F):
    """Independent planar elastica, frame O, in sigma = s / L: X' = cos t, Y' = sin t, t' = M,
    M' = (L^2 / EI)(Fx sin t - Fy cos t) (M = m L / EI), clamped at A with tangent theta0, no tip moment.
    Returns f(s) -> array (x, y, theta) [m, m, rad]."""
    k = L * L / EI

    def rhs(sig, y):
        return np.vstack([np.cos(y[2]), np.sin(y[2]), y[3], k * (F[0] * np.sin(y[2]) - F[1] * np.cos(y[2]))])

    def bc(ya, yb):
        return np.array([ya[0] - A[0] / L, ya[1] - A[1] / L, ya[2] - theta0, yb[3]])

    sig = np.linspace(0.0, 1.0, 50)
    guess = np.vstack([A[0] / L + sig * math.cos(theta0), A[1] / L + sig * math.sin(theta0),
                       np.full_like(sig, theta0), 0 * sig])
    sol = solve_bvp(rhs, bc, sig, guess, tol=1e-10, max_nodes=50000)
    assert sol.success, sol.message

    def at(s):
        y = sol.sol(np.asarray(s) / L)
        return np.array([y[0] * L, y[1] * L, y[2]])
    return at


def test_free_wire_is_straight():
    w = World(ROBOT, scene())
    for l_i in (0.0, 2e-3, 5e-3):
        st = w.update({**HOME, "angle_tube": l_i})
        assert not st.in_contact and np.all(st.tip_force == 0.0)
        d = np.array([math.cos(st.exit_angle), math.sin(st.exit_angle)])
        np.testing.assert_allclose(st.tip, st.exit + 5e-3 * d, atol=1e-15)
        rel = st.centerline - st.exit
        np.testing.assert_allclose(rel[:, 0] * d[1] - rel[:, 1] * d[0], 0.0, atol=1e-15)
        assert st.tip_angle == pytest.approx(st.exit_angle, abs=1e-15)
        th1 = l_i / ROBOT.angle_tube_radius
        np.testing.assert_allclose(st.exit, ROBOT.angle_tube_radius * np.array([math.sin(th1), 1 - math.cos(th1)]))
        # exit-angle deficit: g * min(acos(1 - c/r), theta1), c = 0.05 mm
        c = 0.25e-3 - 0.2e-3
        assert th1 - st.exit_angle == pytest.approx(0.5 * min(math.acos(1 - c / ROBOT.angle_tube_radius), th1))


@pytest.mark.parametrize("friction, stage_y", [(0.3, -1.0e-3), (0.3, -2.0e-3), (0.1, -1.5e-3)])
def test_contact_force_balances_and_shape_is_the_elastica(friction, stage_y):
    sc = scene(surface__friction=friction, puncture__force_threshold=10.0)
    w = World(ROBOT, sc)
    for y in np.linspace(0.0, stage_y, 25):
        st = w.update({**HOME, "stage_y": y})
    assert st.in_contact and not st.punctured
    origin = st.origin_in_world[:2]
    n = sc.surface_normal
    t = np.array([-n[1], n[0]])
    gap = (st.tip - (sc.surface_point - origin)) @ n
    assert abs(gap) < 1e-9
    N, T = st.tip_force @ n, st.tip_force @ t
    assert N == pytest.approx(st.normal_force) and N > 1e-4
    assert abs(T) <= friction * N * (1 + 1e-9)
    if st.slipping:
        assert abs(T) == pytest.approx(friction * N, rel=1e-9)
    ref = elastica(st.exit, st.exit_angle, 5e-3, st.tip_force)(np.linspace(0.0, 5e-3, len(st.centerline)))
    np.testing.assert_allclose(st.centerline, ref[:2].T, atol=1e-9)
    assert st.tip_angle == pytest.approx(ref[2, -1], abs=1e-7)
    assert abs(st.tip_angle - st.exit_angle) > 0.05  # visibly bent


def test_puncture_at_the_threshold_not_below():
    threshold = 0.002
    w = World(ROBOT, scene(surface__friction=0.3, puncture__force_threshold=threshold))
    forces, punctured = [], []
    for y in np.linspace(0.0, -3.0e-3, 121):
        st = w.update({**HOME, "stage_y": y})
        punctured.append(st.punctured)
        forces.append(st.normal_force if not st.punctured else np.nan)
        if st.punctured:
            break
    assert punctured[-1], "never punctured"
    k = punctured.index(True)
    assert all(f < threshold for f in forces[:k])
    # the update that punctured saw N >= threshold: recompute it on a world that never punctures
    w2 = World(ROBOT, scene(surface__friction=0.3, puncture__force_threshold=10.0))
    for y in np.linspace(0.0, -3.0e-3, 121)[:k + 1]:
        st2 = w2.update({**HOME, "stage_y": y})
    assert st2.normal_force >= threshold and not st2.punctured
    # away from the vessel: no puncture at any force
    w3 = World(ROBOT, scene(surface__friction=0.3, puncture__force_threshold=threshold, vessel__entry=[9e-3, 2e-3, 0]))
    assert not any(w3.update({**HOME, "stage_y": y}).punctured for y in np.linspace(0.0, -3.0e-3, 121)[:k + 3])


def punctured_world():
    """A world with a 2 mN puncture threshold poked with the stage (-y) until the wire is in the vessel:
    (scene, world, last state, joints)."""
    sc = scene(surface__friction=0.3, puncture__force_threshold=0.002)
    w = World(ROBOT, sc)
    for y in np.linspace(0.0, -3.0e-3, 121):
        st = w.update({**HOME, "stage_y": y})
        if st.punctured:
            break
    assert st.punctured
    return sc, w, st, {**HOME, "stage_y": y}


def test_in_vessel_wire_follows_channel_and_stent_is_pushed_not_pulled():
    sc, w, st, q = punctured_world()
    sigma0 = st.stent_position
    for l2 in np.linspace(5e-3, 6e-3, 6)[1:]:
        st = w.update({**q, "guide_wire": l2})
        assert st.punctured
        # the outer beam ends on the hole; the inner part lies along x_T
        l_in = l2 - st.beam_length
        assert l_in > 0
        np.testing.assert_allclose(st.tip, st.hole + l_in * sc.vessel_direction, atol=1e-12)
        end = elastica(st.exit, st.exit_angle, st.beam_length, st.tip_force)(st.beam_length)
        np.testing.assert_allclose(end[:2], st.hole, atol=1e-9)
    assert st.stent_position > sigma0  # rides out with the wire
    # pusher extension behind the stent: pushes it; retracting the pusher does not pull it back
    q = {**q, "guide_wire": 6e-3}
    pushed = w.update({**q, "stent_pusher": st.stent_position + 0.3e-3}).stent_position
    assert pushed == pytest.approx(st.stent_position + 0.3e-3)
    assert w.update({**q, "stent_pusher": 0.0}).stent_position == pytest.approx(pushed)


def test_bad_input():
    w = World(ROBOT, scene())
    with pytest.raises(ValueError, match="stage_y"):
        w.update({k: v for k, v in HOME.items() if k != "stage_y"})
    with pytest.raises(ValueError, match="not finite"):
        w.update({**HOME, "guide_wire": float("nan")})
    with pytest.raises(ValueError, match="friction"):
        scene(surface__friction=-1.0)
    with pytest.raises(ValueError, match="normal"):
        scene(surface__normal=[0.0, 0.0, 0.0])


def test_delivered_stent_stays_in_the_vessel_when_the_wire_is_withdrawn():
    """Seed 000 Fig. 5 (f): after delivery the wire is pulled back through the hole; the stent stays where it was
    (world frame), off the wire, still in the vessel."""
    sc, w, st, q = punctured_world()
    for l2 in np.linspace(5e-3, 7e-3, 11)[1:]:
        st = w.update({**q, "guide_wire": l2})
    q = {**q, "stent_pusher": st.beam_length + 0.6e-3}  # push its proximal end 0.6 mm past the hole
    st = w.update({**q, "guide_wire": 7e-3})
    assert st.punctured and st.stent_in_vessel
    hole_w = st.hole + st.origin_in_world[:2]
    depth = (st.stent_point - st.hole) @ sc.vessel_direction
    assert depth > 0.0
    assert w.stent_depth == pytest.approx(depth, abs=1e-12)
    assert not w.stent_delivered  # still on the wire in the hole
    # the stent's proximal end lies on the vessel axis line from H, at sigma - s_H along it
    np.testing.assert_allclose(st.stent_point, st.hole + (st.stent_position - st.beam_length) * sc.vessel_direction,
                               atol=1e-12)
    stent_w = st.stent_point + st.origin_in_world[:2]
    q = {**q, "stent_pusher": 0.0}  # the pusher comes back first (it never pulls the stent)
    np.testing.assert_allclose(w.update({**q, "guide_wire": 7e-3}).stent_point + st.origin_in_world[:2], stent_w,
                               atol=1e-15)
    for l2 in np.linspace(7e-3, 3e-3, 21)[1:]:
        st = w.update({**q, "guide_wire": l2})
    assert not st.punctured  # the wire is out of the hole
    assert st.stent_in_vessel and not st.stent_on_wire
    np.testing.assert_allclose(st.stent_point + st.origin_in_world[:2], stent_w, atol=1e-15)
    np.testing.assert_allclose((stent_w - hole_w) @ sc.vessel_direction, depth, atol=1e-12)
    # delivered: left behind in the vessel, at the target depth within the tolerance (scene.yaml: 1.2 +- 0.3 mm)
    assert w.stent_depth == pytest.approx(depth, abs=1e-12)
    assert w.stent_delivered == (abs(depth - sc.stent_target_depth) <= sc.stent_target_tolerance)
    for target, want in ((depth, True), (depth + 0.29e-3, True), (depth - 0.31e-3, False)):
        w.scene = dataclasses.replace(sc, stent_target_depth=target)
        assert w.stent_delivered is want, (target, depth)
    # moving the robot away does not move the stent
    st = w.update({**q, "guide_wire": 3e-3, "stage_y": 1e-3})
    np.testing.assert_allclose(st.stent_point + st.origin_in_world[:2], stent_w, atol=1e-15)


def test_blocked_channel_pushes_back_on_the_tip():
    """A blockage d_b beyond the hole: nothing until the tip reaches it, then k_b (l_in - d_b) on the tip, carried
    to H as a compression along the wire there (the independent elastica's end tangent), in tip_force too."""
    sc, w, st, q = punctured_world()
    st = w.update({**q, "guide_wire": 5.2e-3})
    l_in0 = float((st.tip - st.hole) @ sc.vessel_direction)
    k_b = 400.0
    blocked = dataclasses.replace(sc, blockage_depth=l_in0 + 0.1e-3, blockage_stiffness=k_b)
    sc2, w2, st2, q2 = punctured_world()
    w2.scene = blocked
    seen = []
    for l2 in np.linspace(5.2e-3, 5.32e-3, 13):   # the 5 mm wire's load turns along it: the beam model's domain
        st2 = w2.update({**q2, "guide_wire": l2})
        assert st2.punctured
        l_in = float((st2.tip - st2.hole) @ blocked.vessel_direction)
        want = k_b * max(l_in - blocked.blockage_depth, 0.0)
        assert st2.blockage_force == pytest.approx(want, rel=1e-9, abs=1e-12)
        end = elastica(st2.exit, st2.exit_angle, st2.beam_length, st2.tip_force)(st2.beam_length)
        t_h = np.array([math.cos(end[2]), math.sin(end[2])])
        assert float(st2.tip_force @ t_h) == pytest.approx(-want, abs=1e-7)   # no friction without t
        assert np.hypot(*st2.tip_force) >= want - 1e-9
        seen.append(want)
    assert seen[0] == 0.0 and seen[-1] > 0.005        # 20 um fed past it: 6 mN (the 5 mm wire's bow takes 5 um)


def test_scene_overlay_and_blockage_parameters():
    from ctr_sim.world import scene_document

    base = Scene.from_yaml(default_scene_path())
    assert math.isnan(base.blockage_depth) and base.blockage_stiffness > 0
    blocked_path = default_scene_path().replace("scene.yaml", "scene_blocked.yaml")
    blocked = Scene.from_yaml(blocked_path)
    assert blocked.blockage_depth == pytest.approx(1.0e-3)
    assert blocked.blockage_stiffness == pytest.approx(500.0)
    for f in dataclasses.fields(Scene):   # everything else is scene.yaml's
        if not f.name.startswith("blockage"):
            np.testing.assert_array_equal(getattr(blocked, f.name), getattr(base, f.name))
    assert scene_document(blocked_path)["procedure"] == scene_document(default_scene_path())["procedure"]
    with pytest.raises(ValueError, match="blockage_depth"):
        Scene.from_dict({**yaml.safe_load(open(default_scene_path())),
                         "vessel": {**yaml.safe_load(open(default_scene_path()))["vessel"], "blockage_depth": -1.0}})


def test_wire_out_of_vessel_is_the_tip_clear_of_the_punctured_hole():
    """The scripted operator's wire_out_of_vessel (World.operator_conditions): False while the tip is through the
    hole, and while it is back out by less than 0.1 mm (no gap to see yet); True once the tip is at least 0.1 mm
    from the hole H, both in frame W.  World.wire_depth: the inserted length along x_T while in, minus the tip's
    distance from H once out."""
    sc, w, st, q = punctured_world()
    w.scene = dataclasses.replace(sc, puncture_force=10.0)   # no second puncture while the wire comes back out
    hole_w = st.hole + st.origin_in_world[:2]
    st = w.update({**q, "guide_wire": 5.3e-3})
    l_in = float((st.tip - st.hole) @ sc.vessel_direction)
    assert st.punctured and l_in > 0.25e-3
    assert w.wire_depth == pytest.approx(l_in, abs=1e-12)
    assert w.operator_conditions()["wire_out_of_vessel"] is False
    assert w.operator_conditions()["wire_in_vessel"] is True
    seen = set()
    for l2 in np.arange(5.3e-3, 4.7e-3, -0.01e-3):
        st = w.update({**q, "guide_wire": l2})
        gap = float(np.hypot(*(st.tip + st.origin_in_world[:2] - hole_w)))
        out = not st.punctured and gap >= 0.1e-3
        assert w.operator_conditions()["wire_out_of_vessel"] is out, (l2, gap)
        assert w.operator_conditions()["wire_in_vessel"] is bool(st.punctured), (l2, gap)
        if not st.punctured:
            assert w.wire_depth == pytest.approx(-gap, abs=1e-12)
        seen.add((bool(st.punctured), out))
    assert seen == {(True, False), (False, False), (False, True)}   # in, out by < 0.1 mm, clear


def test_operator_conditions_without_a_puncture_or_without_a_depth():
    """Never punctured: the wire is in no vessel (wire_depth nan, wire_out_of_vessel True, wire_in_vessel False);
    a depth not known (None) leaves its conditions out, so a segment waiting for one plays as written."""
    w = World(ROBOT, scene())
    assert not w.update(HOME).punctured
    assert math.isnan(w.wire_depth) and w.operator_conditions()["wire_out_of_vessel"] is True
    assert w.operator_conditions()["wire_in_vessel"] is False
    sc = w.scene
    assert sc.operator_conditions(None, None) == {}
    assert set(sc.operator_conditions(math.nan)) == {"stent_at_target"}
    assert sc.operator_conditions(None, 0.05e-3) == {"wire_out_of_vessel": False, "wire_in_vessel": True}  # in
    assert sc.operator_conditions(None, -0.05e-3) == {"wire_out_of_vessel": False, "wire_in_vessel": False}  # lip
    assert sc.operator_conditions(None, -0.2e-3) == {"wire_out_of_vessel": True, "wire_in_vessel": False}
    no_target = dataclasses.replace(sc, stent_target_depth=math.nan)
    assert no_target.operator_conditions(1e-3, -0.2e-3) == {"wire_out_of_vessel": True, "wire_in_vessel": False}
