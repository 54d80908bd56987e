"""Tests of ctr_control.laws against independent references: an analytic zero-load kinematic model (straight
wire beyond A, the physics of an unloaded cantilever) differentiated by central finite differences, and the
StentRobot forward kinematics when it is available."""
import math

import numpy as np
import pytest

from ctr_control import laws

R_I = 9.5493e-3


def fk(q, bias=0.0, r=R_I):
    """Tip B in frame W0 and theta_L2 for an unloaded (straight) wire: A = r (sin t1, 1 - cos t1),
    B = stage + A + l_II (cos(t1 + bias), sin(t1 + bias)), theta_L2 = t1 + bias, t1 = l_I / r."""
    t1 = q[3] / r
    t2 = t1 + bias
    A = np.array([r * math.sin(t1), r * (1 - math.cos(t1)), 0.0])
    return np.asarray(q[:3]) + A + q[5] * np.array([math.cos(t2), math.sin(t2), 0.0]), t2


def fd_jacobian(q, h=1e-7, **kw):
    """Central finite differences of fk: (3x6 tip Jacobian, (6,) angle Jacobian)."""
    J = np.zeros((3, 6))
    a = np.zeros(6)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        (bp, tp), (bm, tm) = fk(q + dq, **kw), fk(q - dq, **kw)
        J[:, i] = (bp - bm) / (2 * h)
        a[i] = (tp - tm) / (2 * h)
    return J, a


def random_q(rng):
    return np.array([*rng.uniform(-2e-3, 2e-3, 3), rng.uniform(0.2e-3, 4.8e-3), rng.uniform(0, 3e-3),
                     rng.uniform(2e-3, 10e-3)])


def random_J(rng):
    """A random 3x6 Jacobian with the stage block = I (J_R = I) and a random 3-D tube block."""
    J = np.hstack([np.eye(3), rng.normal(scale=2.0, size=(3, 3))])
    a = np.concatenate([np.zeros(3), rng.normal(scale=100.0, size=3)])
    a[3] = math.copysign(abs(a[3]) + 10.0, a[3])
    return J, a


@pytest.mark.parametrize("seed", range(20))
def test_orient_tip_velocity_exactly_zero_random(seed):
    rng = np.random.default_rng(seed)
    J, a = random_J(rng)
    rate = rng.uniform(-0.2, 0.2)
    qd = laws.mode_orient(J, a, rate)
    assert np.max(np.abs(J @ qd)) < 1e-9
    assert abs(a @ qd - rate) < 1e-9 * max(1.0, abs(rate))
    assert qd[laws.GUIDE_WIRE] == 0.0 and qd[laws.STENT_PUSHER] == 0.0


@pytest.mark.parametrize("seed", range(10))
def test_orient_against_finite_difference_forward_kinematics(seed):
    rng = np.random.default_rng(100 + seed)
    q = random_q(rng)
    J, a = fd_jacobian(q)
    rate = rng.uniform(-0.1, 0.1)
    qd = laws.mode_orient(J, a, rate)
    h = 1e-3   # [s]: move along qd for +-1 ms and difference the forward kinematics
    (bp, tp), (bm, tm) = fk(q + h * qd), fk(q - h * qd)
    v_tip = (bp - bm) / (2 * h)
    assert np.linalg.norm(v_tip) < 1e-9 + 1e-6 * np.linalg.norm(qd)  # FD truncation O(h^2)
    assert abs((tp - tm) / (2 * h) - rate) < 1e-8


def test_orient_with_correction_moves_tip_by_correction():
    rng = np.random.default_rng(7)
    J, a = random_J(rng)
    vc = np.array([1e-4, -2e-4, 0.0])
    qd = laws.mode_orient(J, a, 0.05, correction=vc)
    np.testing.assert_allclose(J @ qd, vc, atol=1e-12)
    assert abs(a @ qd - 0.05) < 1e-12


def test_seed_compensation_scales_stage_x_only():
    rng = np.random.default_rng(3)
    J, a = random_J(rng)
    q0 = laws.mode_orient(J, a, 0.1)
    q1 = laws.mode_orient(J, a, 0.1, compensation=laws.SEED_COMPENSATION)
    assert q1[0] == pytest.approx(0.75 * q0[0], rel=1e-14)
    np.testing.assert_array_equal(q1[1:], q0[1:])


@pytest.mark.parametrize("seed", range(20))
def test_advance_tip_velocity_parallel_to_xT(seed):
    rng = np.random.default_rng(200 + seed)
    J, _ = random_J(rng)
    ang = rng.uniform(-math.pi, math.pi)
    xT = np.array([math.cos(ang), math.sin(ang), 0.0]) * rng.uniform(0.1, 5)
    feed, stent = rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3)
    qd = laws.mode_advance(J, xT, feed, stent)
    v = J @ qd
    u = xT / np.linalg.norm(xT)
    assert np.linalg.norm(v - (v @ u) * u) < 1e-12
    assert v @ u == pytest.approx(feed, rel=1e-9, abs=1e-15)
    assert qd[laws.GUIDE_WIRE] == feed and qd[laws.STENT_PUSHER] == stent and qd[laws.ANGLE_TUBE] == 0.0


def test_advance_against_forward_kinematics():
    """Parallel to x_T in the FD-differentiated model, for a wire at an angle to x_T."""
    q = np.array([0, 0, 0, 3e-3, 0, 5e-3])
    J, _ = fd_jacobian(q)
    xT = np.array([math.cos(0.2), math.sin(0.2), 0.0])
    qd = laws.mode_advance(J, xT, 0.4e-3)
    h = 1e-3
    v = (fk(q + h * qd)[0] - fk(q - h * qd)[0]) / (2 * h)
    assert np.linalg.norm(np.cross(v, xT)) < 1e-12
    assert v @ xT == pytest.approx(0.4e-3, rel=1e-6)


def test_target_angle_eq25():
    assert laws.target_angle([1, 1, 0]) == pytest.approx(math.pi / 4)
    assert laws.target_angle([-1, 0, 0.3]) == pytest.approx(math.pi)
    assert laws.target_angle([0, -2, 0]) == pytest.approx(-math.pi / 2)
    with pytest.raises(ValueError, match="plane"):
        laws.target_angle([0, 0, 1])
    with pytest.raises(ValueError, match="non-finite"):
        laws.target_angle([np.nan, 1, 0])


def test_auto_orient_rate_bounded_and_stops():
    r, done = laws.auto_orient_rate(0.0, 1.0, max_rate=0.1, gain=2.0, tolerance=0.01)
    assert r == 0.1 and not done
    r, done = laws.auto_orient_rate(0.0, 0.02, max_rate=0.1, gain=2.0, tolerance=0.01)
    assert r == pytest.approx(0.04) and not done
    assert laws.auto_orient_rate(0.0, 0.0099, 0.1, 2.0, 0.01) == (0.0, True)
    # wraps through +-pi the short way
    r, _ = laws.auto_orient_rate(3.1, -3.1, 0.1, 2.0, 0.01)
    assert r > 0
    # integrate the law: reaches the target and stops within tolerance
    th, dt = 0.0, 1e-3
    for _ in range(20000):
        rate, done = laws.auto_orient_rate(th, 0.5, 0.1, 2.0, 1e-3)
        th += rate * dt
    assert done and abs(th - 0.5) <= 1e-3


def test_bad_inputs_raise():
    J, a = random_J(np.random.default_rng(0))
    with pytest.raises(ValueError, match="J"):
        laws.mode_orient(J[:, :5], a, 0.1)
    with pytest.raises(ValueError, match="angle_rate"):
        laws.mode_orient(J, a, float("nan"))
    Jn = J.copy()
    Jn[0, 4] = np.inf
    with pytest.raises(ValueError, match="J"):
        laws.mode_advance(Jn, [1, 0, 0], 1e-4)
    with pytest.raises(ValueError, match="singular"):
        laws.mode_orient(J, np.zeros(6), 0.1)


def test_corrector_advance_is_lateral_only_and_bounded():
    c = laws.TipCorrector(laws.CorrectionGains(kp=5.0, ki=1.0, integral_limit=1e-3, max_speed=1e-3))
    u = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    v = c.advance(np.array([1e-4, 0, 0]), np.zeros(3), u, 1e-3)
    assert abs(v @ u) < 1e-18
    v = c.orient(np.array([1.0, 0, 0]), np.zeros(3), 1e-3)
    assert np.linalg.norm(v) == pytest.approx(1e-3)


def test_estimator_uses_prediction_at_observation_stamp():
    """A constant model bias observed with 80 ms latency: the offset converges to the bias, exactly as the
    geometric series 1 - (1 - g)^k, independent of the motion during the latency."""
    est = laws.TipEstimator(gain=0.5, history=0.5, period=1e-3)
    bias = np.array([1e-4, -5e-5, 0.0, 0.01])
    k = 0
    for i in range(1000):
        t = i * 1e-3
        pred = np.array([1e-3 * t, 2e-3 * t, 0, 0.1 * t])        # moving prediction
        est.predict(t, pred)
        if i % 100 == 99:
            ts = t - 0.08
            truth = np.array([1e-3 * ts, 2e-3 * ts, 0, 0.1 * ts]) + bias
            assert est.observe(ts, truth)
            k += 1
    np.testing.assert_allclose(est.offset, bias * (1 - 0.5 ** k), rtol=1e-9, atol=1e-15)
    assert not est.observe(-1.0, np.zeros(4))   # outside the history
