"""Issue 19 acceptance 3, the over-force scene: the channel blocked 1 mm beyond the hole
(ctr_sim/config/scene_blocked.yaml) and the demo's procedure fed into it in mode II (ctr_sim.closed_loop.
run_procedure, the demo's operator, the fast synthetic vision path).  Required: the feed stops within 2 control
cycles of the force estimate's 95 % upper bound reaching the force limit, the true load stays below 20 mN, and
controller/state names the tip-force hold.

The image-based estimate does not see the blockage's load (docs/limitations.md "An axial load does not show in the
wire's shape"): it pushes along the wire, which between the clamp and the hole is straight, and 20 mN along it
change its shape by far less than a pixel.  The guide wire's actuator feels it: the world's axial load reaches the
simulated driver's plant (sim/joint_loads), its drive force carries it, and the controller's feed-force observer
(ctr_control.supervisor.FeedForceModel) puts its bound into the tip-force hold beside the image-based one.

Measured from the harness log: the bound of each delivered estimate is recomputed with the supervisor's formula
(ctr_control.supervisor.force_upper_bound, z and the limit from controller.yaml), the axial load from the logged
drive forces and velocities with this file's own inversion of the actuator's plant, and both are compared with the
world's truth; the stop is read off the commanded guide_wire and stent_pusher velocities (servo_jv) tick by tick;
the true load is the world's (|tip_force|).  The run ends at the script's end or once the true load is twice the
20 mN bound.  Print the figures with pytest -s."""
import math
import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision", "ctr_control", "ctr_force", "ctr_kinematics"):
    if getattr(sys.modules.get(_name), "__file__", None) is None:  # importlib-mode placeholders
        sys.modules.pop(_name, None)

from ctr_control.core import CoreParams  # noqa: E402
from ctr_common.contract import JOINT_NAMES  # noqa: E402
from ctr_control.modes import Mode  # noqa: E402
from ctr_sim.closed_loop import CONTROLLER_YAML, run_procedure  # noqa: E402
from ctr_sim.report import overforce_figures  # noqa: E402
from ctr_sim.world import default_scene_path  # noqa: E402

BLOCKED_SCENE = default_scene_path().replace("scene.yaml", "scene_blocked.yaml")
TRUE_LOAD_BOUND = 0.020   # [N] issue 19: the true load must stay below it
FEED = [JOINT_NAMES.index("guide_wire"), JOINT_NAMES.index("stent_pusher")]


@pytest.fixture(scope="module")
def run():
    def too_far(cl):
        return cl.state is not None and math.hypot(*cl.state.tip_force) > 2.0 * TRUE_LOAD_BOUND

    cl, log = run_procedure(scene_yaml=BLOCKED_SCENE, fast_vision=True, seed=0, stop=too_far)
    sup = CoreParams.from_yaml(CONTROLLER_YAML).supervisor
    print(f"\nworld's axial load on the guide wire: min {log.feed_load_true.min() * 1e3:.2f} mN; controller's "
          f"estimate min {np.nanmin(log.feed_load) * 1e3:.2f} mN, bound max {log.feed_bound.max() * 1e3:.2f} mN")
    # the estimates the controller took in ADVANCE (mode II, the feed; its limit 15 mN), at the tick that first
    # used each (a hold in mode I, where nothing is fed, is not this scene's)
    ticks = np.minimum(np.ceil(np.array([o.delivered for o in log.observations]) / 1e-3 - 1e-6).astype(int),
                       len(log.t) - 1)
    used = [(o, k) for o, k in zip(log.observations, ticks)
            if o.force_valid and o.delivered <= log.t[-1] and log.mode[k] == Mode.ADVANCE]
    feed_bound = np.where(log.mode == Mode.ADVANCE, log.feed_bound, 0.0)
    fig = overforce_figures([log.t[k] for _, k in used], [o.force for o, _ in used],
                            [o.force_cov for o, _ in used], log.t, log.qdot[:, FEED], log.force_true,
                            sup.force_limit, sup.force_z, feed_bound=feed_bound)
    load = np.hypot(*log.force_true.T)
    print(f"\nover-force scene: run ended at {log.t[-1]:.2f} s, true load max {fig['overforce_true_max_n'] * 1e3:.2f} "
          f"mN; estimates at or above the {sup.force_limit * 1e3:g} mN limit in ADVANCE (used at [s], bound [mN], "
          f"true load then [mN], feed stopped after [cycles]):")
    for t, b, c in fig["overforce_crossings"]:
        print(f"  {t:8.3f}  {b * 1e3:7.2f}  {load[int(np.searchsorted(log.t, t - 1e-9))] * 1e3:6.2f}  {c}")
    print(f"  reasons at the end: {log.reasons[-2:]}")
    return cl, log, fig, sup


def test_the_tip_reaches_the_blockage_in_mode_two(run):
    """The scene does what it is for: the wire is fed into the channel in ADVANCE and its tip loads the
    obstacle 1 mm beyond the hole (the world's own blockage load, beside the through-hole geometry)."""
    cl, log, _, _ = run
    st = cl.state
    assert st.punctured and log.mode[-1] == Mode.ADVANCE
    depth = float((st.tip - st.hole) @ cl.scene.vessel_direction)
    assert depth > cl.scene.blockage_depth
    assert st.blockage_force == pytest.approx(cl.scene.blockage_stiffness * (depth - cl.scene.blockage_depth))
    assert st.blockage_force > 0.5 * TRUE_LOAD_BOUND or math.hypot(*st.tip_force) < TRUE_LOAD_BOUND


def test_the_axial_load_estimate_is_the_worlds(run):
    """The controller's axial load (the compiled observer on measured_js) against the world's truth and against an
    independent inversion of the actuator's plant m dv/dt = u + f - b v (scipy's matrix exponential of the
    state-space form, not the observer's closed form): where the world's load held over the last two ticks, all
    three agree; and at rest against the obstacle the axial load is the blockage's own (the wire straight from A
    through H along x_T: F . t_A = -k_b (l_in - d_b), to the wire's residual bend)."""
    from scipy.linalg import expm

    cl, log, _, _ = run
    model = CoreParams.from_yaml(CONTROLLER_YAML).feed_force
    assert model is not None
    gw = JOINT_NAMES.index("guide_wire")
    v, u = log.joint_velocity[:, gw], log.effort[:, gw]
    # one period of the plant, [v; 1] -> [v'; 1] with the input u + f held: v1 = e^(-b h/m) v0 + g (u + f)
    a = np.array([[-model.damping / model.mass, 1.0 / model.mass], [0.0, 0.0]])
    phi = expm(a * 1e-3)
    f_indep = (v[1:] - phi[0, 0] * v[:-1]) / phi[0, 1] - u[1:]
    steady = np.flatnonzero((log.feed_load_true[2:] == log.feed_load_true[1:-1])
                            & (log.feed_load_true[1:-1] == log.feed_load_true[:-2])) + 2
    assert steady.size > 1000
    np.testing.assert_allclose(log.feed_load[steady], f_indep[steady - 1], atol=1e-7)
    np.testing.assert_allclose(log.feed_load[steady], log.feed_load_true[steady - 1], atol=1e-7)
    st = cl.state
    assert st.blockage_force > 5e-3
    assert st.feed_load == pytest.approx(-st.blockage_force, rel=0.02)


def test_every_bound_crossing_stops_the_feed_within_two_cycles(run):
    """Each estimate whose recomputed bound, and each tick whose axial-load bound, is at or above the limit in
    ADVANCE: both feed commands zero within 2 ticks of the tick that first used it, and still zero for the next
    100 ticks (the operator keeps feeding).  The stop itself is also checked on a crossing made by hand
    (ctr_control/test/test_core.py, test_force_above_limit_stops_feed_within_two_cycles)."""
    _, log, fig, sup = run
    assert fig["overforce_crossings"]
    assert fig["overforce_stop_cycles"] is not None and fig["overforce_stop_cycles"] <= 2, fig["overforce_crossings"]
    for t, _, cycles in fig["overforce_crossings"]:
        k = int(np.searchsorted(log.t, t - 1e-9)) + cycles
        assert np.all(log.qdot[k:k + 100][:, FEED] == 0.0), t


def test_the_operator_is_told_the_tip_force_hold(run):
    """controller/state's text (what the joystick node and the demo's terminal show) names the hold within the
    same 2 ticks of each crossing, with the bound and the limit."""
    _, log, fig, sup = run
    for t, _, _ in fig["overforce_crossings"]:
        shown = [text for tr, text in log.reasons if tr <= t + 2e-3 + 1e-9][-1:]
        assert shown and "tip force hold: upper bound" in shown[0] and f"limit {sup.force_limit}" in shown[0], \
            (t, shown)


def test_the_blockage_load_is_seen_before_the_true_load_reaches_20_mN(run):
    """The crossing that matters: after the tip met the obstacle (its depth beyond the hole along x_T past
    blockage_depth, from the logged geometry), before the true load reached 20 mN."""
    cl, log, fig, _ = run
    load = np.hypot(*log.force_true.T)
    depth = (log.tip_world - log.hole_world) @ cl.scene.vessel_direction   # nan before the puncture
    met = log.first_time(log.punctured & (np.nan_to_num(depth) > cl.scene.blockage_depth))
    assert math.isfinite(met)
    over = log.first_time(load >= TRUE_LOAD_BOUND)
    seen = [t for t, _, _ in fig["overforce_crossings"] if t >= met]
    assert seen and (math.isnan(over) or seen[0] < over), (met, over, fig["overforce_crossings"])


def test_the_true_load_stays_below_20_mN(run):
    _, log, fig, _ = run
    assert fig["overforce_true_max_n"] < TRUE_LOAD_BOUND, fig
