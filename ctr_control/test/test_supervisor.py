"""Tests of ctr_control.supervisor: every rule at threshold - eps (no action) and threshold + eps (action)."""
import math
import os

import numpy as np
import pytest

from ctr_control.modes import Mode
from ctr_control.supervisor import (JointLimits, Supervisor, SupervisorParams,
                                    force_upper_bound)

ROBOT_YAML = os.path.join(os.path.dirname(__file__), "..", "..", "ctr_kinematics", "config", "robot.yaml")
EPS = 1e-6
DT = 1e-3
Q = np.array([0.0, 0.0, 0.0, 2.5e-3, 1e-3, 5e-3])
QD = np.array([1e-6, -1e-6, 0.0, 2e-6, 0.0, 1e-6])     # small: below every saturation


def sup(**kw):
    return Supervisor(JointLimits.from_yaml(ROBOT_YAML), SupervisorParams(**kw))


def run(s, t=10.0, qdot=QD, q=Q, js_age=0.0, cmd_age=0.0, mode=Mode.ORIENT, obs_age=0.0, **kw):
    return s.check(t, qdot, q, t - js_age, t - cmd_age, mode, DT, obs_stamp=t - obs_age, **kw)


def test_limits_from_robot_yaml():
    lim = JointLimits.from_yaml(ROBOT_YAML)
    assert lim.v_max[0] == 2.0e-3 and lim.q_max[3] == 7.5e-3 and lim.a_max[5] == 10.0e-3
    with pytest.raises(ValueError, match="stage_z"):
        JointLimits.from_dict({"stage_x": {}, "stage_y": {}, "angle_tube": {}})
    full = {n: {"min": 0, "max": 1, "max_velocity": 1, "max_acceleration": 1} for n in
            ("stage_x", "stage_y", "stage_z", "angle_tube", "stent_pusher", "guide_wire")}
    full["stage_y"] = {"min": 0}
    with pytest.raises(ValueError, match="stage_y: missing field 'max'"):
        JointLimits.from_dict(full)


def test_pass_through_when_nothing_is_wrong():
    r = run(sup())
    assert not r.reasons and not r.stopped and r.fault == ""
    np.testing.assert_array_equal(r.qdot, QD)


@pytest.mark.parametrize("field,thr,kw", [("cmd_age", 0.1, "command_timeout"),
                                          ("obs_age", 0.3, "observation_timeout_advance")])
def test_stale_inputs(field, thr, kw):
    mode = Mode.ADVANCE
    r = run(sup(), mode=mode, **{field: thr - EPS})
    assert not r.stopped
    r = run(sup(), mode=mode, **{field: thr + EPS})
    assert r.stopped and not np.any(r.qdot) and r.fault == ""


def test_stale_observation_only_matters_in_advance():
    assert not run(sup(), mode=Mode.ORIENT, obs_age=1.0).stopped


def test_stale_joint_state_faults():
    assert run(sup(), js_age=0.02 - EPS).fault == ""
    r = run(sup(), js_age=0.02 + EPS)
    assert "measured_js" in r.fault and not np.any(r.qdot)


@pytest.mark.parametrize("where", ["qdot", "q", "J", "force", "t"])
def test_non_finite_anything_gives_zero_and_reason(where):
    s = sup()
    kw = dict(force=np.array([1e-3, 0, 0]), force_cov=np.eye(2) * 1e-8, force_valid=True, J=np.ones((3, 6)))
    args = dict(qdot=QD.copy(), q=Q.copy())
    if where in args:
        args[where][1] = np.nan
    elif where == "t":
        kw["t"] = math.nan
    elif where == "force":
        kw["force"] = np.array([np.nan, 0, 0])
    else:
        kw["J"] = np.full((3, 6), np.inf)
    r = run(s, **args, **kw)
    assert r.stopped and not np.any(r.qdot) and "non-finite" in r.reasons[0]


def test_force_bound_closed_form():
    # along the force direction (x) the variance is S_xx: bound = |F| + 1.645 sqrt(S_xx)
    assert force_upper_bound([3e-3, 0, 0], [[4e-6, 1e-6], [1e-6, 9e-6]]) == pytest.approx(3e-3 + 1.645 * 2e-3)
    # diagonal direction
    u = np.array([1, 1]) / math.sqrt(2)
    S = np.array([[4e-6, 1e-6], [1e-6, 9e-6]])
    assert force_upper_bound([1e-3, 1e-3], S) == pytest.approx(math.sqrt(2) * 1e-3 + 1.645 * math.sqrt(u @ S @ u))
    # zero force: the largest eigenvalue
    assert force_upper_bound([0, 0], np.diag([1e-6, 4e-6])) == pytest.approx(1.645 * 2e-3)


def test_force_limit_threshold_and_latch():
    lim, sd = 0.015, 1e-3
    S = np.eye(2) * sd ** 2
    s = sup(force_limit=lim, force_release=0.8)
    below = np.array([lim - 1.645 * sd - EPS, 0, 0])
    above = np.array([lim - 1.645 * sd + EPS, 0, 0])
    assert not run(s, force=below, force_cov=S, force_valid=True).stopped
    r = run(s, force=above, force_cov=S, force_valid=True)
    assert r.stopped and not np.any(r.qdot) and "tip force" in r.reasons[0]
    # an invalid estimate neither releases the hold nor replaces the bound the hold reports (0.02 N, distinct
    # from the limit that the message also names)
    assert run(s, force=np.array([0.02 - 1.645 * sd, 0, 0]), force_cov=S, force_valid=True).stopped
    r = run(s, force=np.zeros(3), force_cov=S, force_valid=False)
    assert r.stopped and "upper bound 0.02 N" in r.reasons[0], r.reasons
    # stays held until the bound falls below 0.8 * limit
    assert run(s, force=below, force_cov=S, force_valid=True).stopped
    r = run(s, force=np.array([0.8 * lim - 1.645 * sd - EPS, 0, 0]), force_cov=S, force_valid=True)
    assert not r.stopped


def test_a_no_contact_verdicts_band_can_release_a_hold_and_never_makes_one():
    """A hold latched by a wide valid estimate (bound 2 + 22 = 24 mN): a "no contact" verdict's band lowers the
    bound it stands on where it is tighter (z sqrt(largest eigenvalue): 1.645 x 10 mN = 16.45 mN, still held, then
    1.645 x 4 mN = 6.58 mN, under 0.8 x the 15 mN limit: released); an invalid estimate without a band changes
    nothing; without a hold, a verdict with a band wider than the limit (1.645 x 124 mN) holds nothing."""
    lim = 0.015
    s = sup(force_limit=lim, force_release=0.8)
    wide = np.diag([1e-6, (0.022 / 1.645) ** 2])         # along y: bound 2 mN + 22 mN
    assert run(s, force=np.array([0.0, 0.002, 0.0]), force_cov=wide, force_valid=True).stopped
    r = run(s, force=np.zeros(3), force_cov=np.zeros((2, 2)), force_valid=False)
    assert r.stopped and "0.024 N (latest valid estimate)" in r.reasons[0], r.reasons    # no band: nothing new
    r = run(s, force=np.zeros(3), force_cov=np.diag([1e-8, 0.01 ** 2]), force_valid=False, force_zero_band=True)
    assert r.stopped and "0.01645 N (latest estimate: no contact, within its band)" in r.reasons[0], r.reasons
    r = run(s, force=np.zeros(3), force_cov=np.diag([1e-8, 0.02 ** 2]), force_valid=False, force_zero_band=True)
    assert r.stopped and "0.01645 N" in r.reasons[0]                  # a wider band than the bound: nothing new
    r = run(s, force=np.zeros(3), force_cov=np.diag([0.004 ** 2, 0.001 ** 2]), force_valid=False,
            force_zero_band=True)
    assert not r.stopped and r.force_bound == pytest.approx(1.645 * 0.004)
    free = sup(force_limit=lim, force_release=0.8)
    r = run(free, force=np.zeros(3), force_cov=np.diag([1e-8, 0.124 ** 2]), force_valid=False, force_zero_band=True)
    assert not r.stopped and not free.force_latched


def test_force_hold_latched_in_advance_survives_a_change_to_idle():
    """A hold latched at the mode II limit is judged by that limit in IDLE too (IDLE's own, higher limit is for
    the deliberate poke): held at a bound between the two limits, released below release * the mode II limit;
    a latch that starts in IDLE uses IDLE's limit."""
    lim, idle, sd = 0.015, 0.050, 1e-3
    S = np.eye(2) * sd ** 2
    s = sup(force_limit=lim, idle_force_limit=idle, force_release=0.8)

    def f(bound):
        return np.array([bound - 1.645 * sd, 0, 0])
    assert run(s, mode=Mode.ADVANCE, force=f(0.016), force_cov=S, force_valid=True).stopped
    r = run(s, mode=Mode.IDLE, force=f(0.016), force_cov=S, force_valid=True)
    assert r.stopped and "limit 0.015 N in IDLE" in r.reasons[0], r.reasons
    assert run(s, mode=Mode.IDLE, force=f(0.8 * lim + EPS), force_cov=S, force_valid=True).stopped
    assert not run(s, mode=Mode.IDLE, force=f(0.8 * lim - EPS), force_cov=S, force_valid=True).stopped
    # released: IDLE's own limit again (a poke at 30 mN moves, 50 mN holds)
    assert not run(s, mode=Mode.IDLE, force=f(0.030), force_cov=S, force_valid=True).stopped
    assert run(s, mode=Mode.IDLE, force=f(idle + EPS), force_cov=S, force_valid=True).stopped
    assert run(s, mode=Mode.IDLE, force=f(0.8 * idle + EPS), force_cov=S, force_valid=True).stopped
    assert not run(s, mode=Mode.IDLE, force=f(0.8 * idle - EPS), force_cov=S, force_valid=True).stopped


def test_ill_conditioned():
    s = sup(min_singular_value=1e-3, max_condition=1e4)
    assert not run(s, conditioning=(1e-3 + EPS, 10.0)).stopped
    assert run(s, conditioning=(1e-3 - EPS, 10.0)).stopped
    assert not run(s, conditioning=(1.0, 1e4 - 1e-3)).stopped
    assert run(s, conditioning=(1.0, 1e4 + 1e-3)).stopped


def test_conditioning_values():
    smin, cond = Supervisor.conditioning(np.diag([2.0, 1.0, 0.5, 0.25]))
    assert smin == pytest.approx(0.25) and cond == pytest.approx(8.0)


def test_joint_limit_no_motion_further_in():
    s = sup()
    lim = s.limits
    q = Q.copy()
    q[3] = lim.q_max[3] + EPS                                  # past the angle tube's max
    r = run(s, q=q)
    assert r.stopped and "angle_tube" in r.reasons[0]
    out = QD.copy()
    out[3] = -2e-6
    assert not run(sup(), q=q, qdot=out).stopped                 # moving out of the limit is allowed
    q[3] = lim.q_max[3] - 1e-8                                 # just inside: scaled so it stops at the limit
    r = run(sup(), q=q, qdot=np.array([0, 0, 0, 1e-3, 0, 0]))
    assert not r.stopped and q[3] + r.qdot[3] * DT == pytest.approx(lim.q_max[3], abs=1e-15)
    q[3] = lim.q_min[3] - EPS
    d = np.zeros(6)
    d[3] = -1e-6
    assert run(sup(), q=q, qdot=d).stopped


def test_workspace_guard():
    s = sup(workspace_min=[-1e-3, -1e-3, -1e-3], workspace_max=[1e-3, 1e-3, 1e-3])
    J = np.hstack([np.eye(3), np.zeros((3, 3))])
    qd = np.array([1e-6, 0, 0, 0, 0, 0])
    assert not run(s, qdot=qd, J=J, tip=np.array([1e-3 - EPS, 0, 0])).stopped
    assert run(s, qdot=qd, J=J, tip=np.array([1e-3 + EPS, 0, 0])).stopped
    assert not run(s, qdot=-qd, J=J, tip=np.array([1e-3 + EPS, 0, 0])).stopped


def test_velocity_saturation_scales_whole_vector():
    s = sup()
    vmax = s.limits.v_max
    qd = np.array([0.0, 0.0, 0.0, vmax[3] * (1 - 1e-9), 0, 0.5 * vmax[5]])
    s.prev[:] = qd
    r = run(s, qdot=qd)
    np.testing.assert_array_equal(r.qdot, qd)
    qd2 = qd.copy()
    qd2[3] = vmax[3] * 2
    qd2[5] = vmax[5] * 0.5
    s.prev[:] = qd2 / 2
    r = run(s, qdot=qd2)
    assert r.qdot[3] == pytest.approx(vmax[3]) and r.qdot[5] == pytest.approx(0.25 * vmax[5])


def test_acceleration_saturation():
    s = sup()
    amax = s.limits.a_max
    qd = np.zeros(6)
    qd[0] = amax[0] * DT * (1 - 1e-6)
    np.testing.assert_array_equal(run(s, qdot=qd).qdot, qd)
    s.reset()
    qd[0] = amax[0] * DT * 2
    qd[1] = amax[1] * DT
    r = run(s, qdot=qd)
    assert r.qdot[0] == pytest.approx(amax[0] * DT) and r.qdot[1] == pytest.approx(0.5 * amax[1] * DT)


@pytest.mark.parametrize("mode", [Mode.IDLE, Mode.ORIENT, Mode.ADVANCE])
def test_force_sensing_lost_holds_at_its_timeout(mode):
    # the newest known force (measured_cf) ages: no hold below the timeout, a hold at it, free or in contact,
    # in every mode (IDLE too: a blind stage jog can pull a trapped wire)
    for contact in (False, True):
        kw = dict(mode=mode, known_force_contact=contact)
        r = run(sup(force_sensing_timeout=0.75), known_force_stamp=10.0 - (0.75 - EPS), **kw)
        assert not r.stopped, r.reasons
        r = run(sup(force_sensing_timeout=0.75), known_force_stamp=10.0 - (0.75 + EPS), **kw)
        assert r.stopped and not np.any(r.qdot) and "force sensing lost" in r.reasons[0], r.reasons
        assert ("a contact" if contact else "free") in r.reasons[0]


def test_force_sensing_lost_is_not_armed_before_a_known_force_and_not_latched():
    s = sup(force_sensing_timeout=0.75)
    # not armed before the first known force: a controller without a force node is not held
    assert not run(s, mode=Mode.ADVANCE, known_force_stamp=None).stopped
    assert run(s, mode=Mode.IDLE, known_force_stamp=8.0, known_force_contact=True).stopped
    # not latched: a fresh known force ends the hold
    assert not run(s, mode=Mode.IDLE, known_force_stamp=10.0, known_force_contact=True).stopped
    with pytest.raises(ValueError, match="force_sensing_timeout"):
        sup(force_sensing_timeout=0.0)
    r = run(s, known_force_stamp=math.nan)
    assert r.stopped and "non-finite" in r.reasons[0]


def feed_model(**kw):
    from ctr_control.supervisor import FeedForceModel
    return FeedForceModel(**kw)


def test_feed_force_observer_inverts_the_actuator_plant():
    """The observer against an independent integration (solve_ivp) of m dv/dt = u + f(t) - b v with a drive force
    held for each 1 ms period (random, as a PID's): it recovers the load of each period to 1e-9 N; a sample 2 ms
    after the previous one (a lost message: u was not one value between them) gives no estimate; and for a load
    growing at r [N/s] (a feed into a spring) the stopping margin is r (latency + |v| / (2 a_max))."""
    from scipy.integrate import solve_ivp

    m = feed_model(mass=0.1, damping=5.0, std=0.5e-3, max_gap=1.5e-3, latency=0.01, rate_window=0.02)
    obs = m.observer()
    rng = np.random.default_rng(3)
    v, t = 0.0, 0.0
    assert not obs.update(t, v, 0.0)      # the first sample has no predecessor
    for k in range(200):
        u, f = rng.normal(0.0, 0.05), -0.02 * (k >= 100)
        sol = solve_ivp(lambda _t, y: [(u + f - m.damping * y[0]) / m.mass], (0, 1e-3), [v], rtol=1e-12, atol=1e-15)
        v, t = float(sol.y[0, -1]), t + 1e-3
        assert obs.update(t, v, u)
        assert obs.load == pytest.approx(f, abs=1e-9)
    assert not obs.update(t + 2e-3, v, 0.0) and obs.stamp == pytest.approx(t)
    # a ramp of the load at r = 0.2 N/s with the wire at 0.4 mm/s
    ramp = m.observer()
    r, v = 0.2, 0.4e-3
    for k in range(60):
        ramp.update(k * 1e-3, v, m.damping * v + r * k * 1e-3)   # steady speed: u = b v - f, f = -r t
    assert ramp.rate == pytest.approx(r, rel=1e-9)
    assert ramp.stop_margin(v, 10e-3) == pytest.approx(r * (0.01 + v / (2 * 10e-3)), rel=1e-9)


def test_feed_force_in_the_tip_force_hold_lets_the_wire_be_pulled_back_only():
    """The axial load's bound |f| + z std + margin joins the tip-force hold (the larger bound holds) at its
    threshold and not below; while it alone holds, a retraction of the guide wire and the stent pusher passes and
    every other motion, the feed included, is zero; with an image-based bound above the release level too,
    nothing moves; it releases when |f| + z std falls below release times the smaller of the limit and its value
    when the hold began."""
    lim, sd = 0.015, 0.5e-3
    s = sup(force_limit=lim, force_release=0.8)
    qd = np.array([1e-6, 0, 0, 0, -2e-6, -2e-6])     # a retraction of the wire and the pusher, the stage moving
    fwd = np.array([1e-6, 0, 0, 0, 2e-6, 2e-6])
    edge = lim - 1.645 * sd
    r = run(s, qdot=fwd, feed_load=-(edge - 1e-3 - EPS), feed_std=sd, feed_margin=1e-3)
    assert not r.stopped and r.feed_bound == pytest.approx(lim - EPS)
    r = run(s, qdot=fwd, feed_load=-(edge - 1e-3 + EPS), feed_std=sd, feed_margin=1e-3)
    assert r.stopped and not np.any(r.qdot) and "axial load" in r.reasons[0] and "retraction" in r.reasons[0]
    r = run(s, qdot=qd, feed_load=-(edge + EPS), feed_std=sd)
    assert not r.stopped and np.array_equal(r.qdot, [0, 0, 0, 0, -2e-6, -2e-6])
    # the image-based bound also high: nothing moves
    S = np.eye(2) * 1e-12
    r = run(s, qdot=qd, feed_load=-(edge + EPS), feed_std=sd, force=np.array([0.8 * lim, 0, 0]), force_cov=S,
            force_valid=True)
    assert r.stopped and not np.any(r.qdot)
    # the hold came with the stopping margin at |f| + z std = lim - 1 mN: the feed's coming to rest (the margin
    # gone, below 0.8 * limit) does not release it; the load falling below 0.8 times that does
    rest = lim - 1e-3
    r = run(s, qdot=fwd, feed_load=-(0.8 * lim - 1.645 * sd - EPS), feed_std=sd, force=np.zeros(3), force_cov=S,
            force_valid=True)
    assert r.stopped and f"latched until below {0.8 * rest:.3g} N" in r.reasons[0], r.reasons
    r = run(s, qdot=fwd, feed_load=-(0.8 * rest - 1.645 * sd - EPS), feed_std=sd, force=np.zeros(3), force_cov=S,
            force_valid=True)
    assert not r.stopped and np.array_equal(r.qdot, fwd)
