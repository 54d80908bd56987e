"""Tests of the force-guided contact law (laws.contact_relief, compiled): its closed form on hand-made loads,
and against the simulator's mechanics (ctr_sim.world, the wire through a punctured vessel wall), where moving
the stage by the law must relieve a known load on the tissue."""
import math

import numpy as np
import pytest
import yaml

from ctr_control import _core, laws
from ctr_sim.world import Scene, World, default_scene_path

EI = 57.85e9 * math.pi * (0.07e-3) ** 4 / 64    # robot.yaml's wire [N m^2]


class _Robot:
    angle_tube_radius = 9.5493e-3
    wire_EI = EI


def lateral(axis_angle):
    return np.array([-math.sin(axis_angle), math.cos(axis_angle)])


def test_relief_closed_form():
    """f = F.n = 3 mN across an axis along x_O, sigma_n = 0.1 mN: v = (3 - 1.645 x 0.1) mN / (k tau) along +y."""
    p = laws.ContactRelief(stiffness=60.0, time_constant=0.3, max_speed=0.3e-3, max_age=0.3, band=0.0)
    cov = np.diag([1e-6, 1e-8])                 # axial std 1 mN (barely seen), lateral 0.1 mN
    v = laws.contact_relief([0.5e-3, 3e-3], cov, 0.0, p, z=1.645)
    np.testing.assert_allclose(v, [0.0, (3e-3 - 1.645e-4) / (60.0 * 0.3), 0.0], rtol=1e-12, atol=1e-18)
    banded = laws.ContactRelief(stiffness=60.0, time_constant=0.3, max_speed=0.3e-3, max_age=0.3, band=0.5e-3)
    np.testing.assert_allclose(laws.contact_relief([0.5e-3, 3e-3], cov, 0.0, banded, z=1.645),
                               [0.0, (3e-3 - 1.645e-4 - 0.5e-3) / (60.0 * 0.3), 0.0], rtol=1e-12, atol=1e-18)
    assert np.all(laws.contact_relief([0.0, 6.5e-4], cov, 0.0, banded, z=1.645) == 0.0)
    # the axial part moves nothing, whatever its size; a load within z sigma of zero moves nothing
    assert np.all(laws.contact_relief([5e-3, 0.0], cov, 0.0, p) == 0.0)
    assert np.all(laws.contact_relief([0.0, 1.6e-4], cov, 0.0, p, z=1.645) == 0.0)
    # rotated with the axis; the sign follows the load; the speed cap
    a = math.radians(35.0)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    v_rot = laws.contact_relief(R @ [0.5e-3, -3e-3], R @ cov @ R.T, a, p)
    np.testing.assert_allclose(v_rot[:2], -(R @ v[:2]), rtol=1e-12, atol=1e-18)
    fast = laws.contact_relief([0.0, 0.1], cov, 0.0, p)
    np.testing.assert_allclose(fast, [0.0, p.max_speed, 0.0], rtol=1e-12)


def test_relief_rejects_bad_input():
    p = laws.ContactRelief()
    with pytest.raises(ValueError, match="non-finite"):
        laws.contact_relief([np.nan, 0.0], np.eye(2), 0.0, p)
    with pytest.raises(ValueError, match="shape|covariance"):
        laws.contact_relief([0.0, 0.0], np.eye(3), 0.0, p)
    for name in ("stiffness", "time_constant", "max_speed", "max_age"):
        with pytest.raises(ValueError, match=name):
            laws.ContactRelief(**{name: 0.0})
    with pytest.raises(ValueError, match="band"):
        laws.ContactRelief(band=-1e-3)
    # the tick's own entry point gives zero on non-finite input (it never raises inside the loop)
    assert _core.contact_relief([np.nan, 1e-3], [1e-8, 0, 0, 1e-8], 0.0, 1.645, p.compiled()) == [0.0, 0.0, 0.0]
    assert _core.contact_relief([0.0, 1e-3], [np.inf, 0, 0, np.inf], 0.0, 1.645, p.compiled()) == [0.0, 0.0, 0.0]


def punctured_world():
    """The demo's scene (scene.yaml as shipped) from its procedure's start (the wire retracted to 1.5 mm), the stage
    poked (-y) until the wire is through the channel wall, then 0.3 mm of wire fed in as the demo's `seat` does:
    (scene, world, state, joints).  The tissue then loads the wire at the hole with a few mN."""
    sc = Scene.from_yaml(default_scene_path())
    with open(default_scene_path()) as fh:
        q = dict(yaml.safe_load(fh)["procedure"]["initial_joints"])
    w = World(_Robot(), sc)
    for y in np.arange(0.0, -3.0e-3, -5e-6):
        q["stage_y"] = y
        st = w.update(q)
        if st.punctured:
            break
    assert st.punctured
    l2 = q["guide_wire"]
    for dl in np.linspace(0.0, 0.3e-3, 7)[1:]:
        q["guide_wire"] = l2 + dl
        st = w.update(q)
        assert st.punctured
    return sc, w, st, q


@pytest.mark.parametrize("z", [1.0, 1.645])
def test_relief_unloads_the_tissue_in_the_simulated_world(z):
    """The wire through the hole, loaded by the tissue (about 10 mN); the law driven at the camera's 10 Hz with the
    true load as the estimate, a lateral std of 0.2 mN and the stiffness 3 EI / s^3 of the wire's length s from
    A to the hole: within 30 frames (3 s) the lateral load is inside the z sigma band and below a fifth of its
    start, it never overshoots the band by more than sigma, and the wire stays through the hole (the hole fixed
    in the world, the inserted length within 20 um of its start)."""
    sc, w, st, q = punctured_world()
    s_hole = float(np.hypot(*(st.hole - st.exit)))
    p = laws.ContactRelief(stiffness=3.0 * EI / s_hole**3, time_constant=0.3, max_speed=0.3e-3, band=0.0)
    n = lateral(st.exit_angle)
    sig_lat, sig_ax = 0.2e-3, 2e-3
    t = np.array([n[1], -n[0]])
    cov = sig_ax**2 * np.outer(t, t) + sig_lat**2 * np.outer(n, n)
    f0 = float(st.tip_force @ n)
    assert abs(f0) > 5e-3, f0                               # a load the law must act on
    l_in0 = float(np.hypot(*(st.tip - st.hole)))
    hole_w0 = st.hole + [q["stage_x"], q["stage_y"]]       # frame O moves with the stage; W does not
    dt, loads = 0.1, []
    for _ in range(30):
        v = laws.contact_relief(st.tip_force, cov, st.exit_angle, p, z=z)
        assert abs(v[:2] @ t) < 1e-15 and v[2] == 0.0         # across the wire only
        q["stage_x"] += v[0] * dt
        q["stage_y"] += v[1] * dt
        st = w.update(q)
        assert st.punctured
        f = float(st.tip_force @ n)
        loads.append(f)
        assert f * np.sign(f0) > -(z + 1.0) * sig_lat     # no overshoot past the band
        assert abs(np.hypot(*(st.tip - st.hole)) - l_in0) < 20e-6
        np.testing.assert_allclose(st.hole + [q["stage_x"], q["stage_y"]], hole_w0, atol=1e-12)
    assert abs(loads[-1]) <= z * sig_lat * 1.001, (f0, loads[-1])
    assert abs(loads[-1]) < 0.2 * abs(f0)
