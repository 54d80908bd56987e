"""ctr_sim.report.supervisor_reasons: time per reason from controller/state's fault field."""
import numpy as np
import pytest

from ctr_sim.report import Series, supervisor_reasons


def test_reasons_are_timed_by_the_state_stream_and_capped_at_gaps():
    # 50 Hz states: 1 s of a hold, then 0.5 s of a hold plus a refusal, then a 5 s gap, then nothing
    t = np.concatenate([np.arange(50) * 0.02, 1.0 + np.arange(25) * 0.02, [6.5, 6.52]])
    fault = (["force sensing lost: no known tip force for 0.8 s"] * 50
             + ["refused: wire not parallel to x_T: 0.19 rad; force sensing lost: no known tip force for 2 s"] * 25
             + ["", ""])
    st = Series(t=t, v={"fault": np.array(fault)})
    got = {k: (total, first) for k, total, first in supervisor_reasons(st, gap_s=0.1)}
    assert set(got) == {"force sensing lost", "refused"}
    # 75 messages of 20 ms each, the last one before the 5 s gap counted 0.1 s (the cap), not 5 s
    assert got["force sensing lost"][0] == pytest.approx(74 * 0.02 + 0.1)
    assert got["refused"][0] == pytest.approx(24 * 0.02 + 0.1)
    assert got["force sensing lost"][1] == 0.0 and got["refused"][1] == pytest.approx(1.0)
    assert [k for k, _, _ in supervisor_reasons(st)][0] == "force sensing lost"   # longest first
    assert supervisor_reasons(Series(t=np.array([]), v={"fault": np.array([])})) == []


def test_the_scripted_operators_waits_come_from_the_joystick_diagnostics():
    from ctr_sim.report import RunData, metrics

    run = RunData(diag={"/ctr_joystick": {"paused_s": "12.340", "fault_recoveries": "2", "_message": "ok"},
                        "/ctr_microscope": {"stent_delivered": "false", "_message": "ok"}})
    out = metrics(run)
    assert out["operator_paused_s"] == 12.34 and out["operator_fault_resets"] == 2 and out["operator_gave_up"] == ""
    assert out["stent_delivered"] is False
    why = "max_pause_s (80 s) spent: held (observation stale in ADVANCE: hold)"
    gave_up = metrics(RunData(diag={"/ctr_joystick": {"paused_s": "80.0", "gave_up": why}}))
    assert gave_up["operator_gave_up"] == why
    # a time-based script (no paused_s in its diagnostics) gives no such keys
    assert "operator_paused_s" not in metrics(RunData(diag={"/ctr_joystick": {"segment": "poke"}}))


def test_vision_tip_angle_is_scored_where_an_image_shows_the_tip_direction():
    """A synthetic run: 1 s free, then punctured at t = 1 s with the tip fed 1 mm/s along x_T (30 deg) from a hole
    at the world point where the tip was.  Vision's tip angle is 0.2 deg off everywhere except while less than
    TIP_OBSERVABLE_LENGTH is through the hole, where it reads 10 deg off.  inserted_length recovers l_in from the
    world tip alone; vision_tip_angle_rms_rad is 0.2 deg, the all-frame figure mixes in the 10 deg frames."""
    from ctr_sim.report import TIP_OBSERVABLE_LENGTH, RunData, inserted_length, metrics

    x_t = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])
    t = np.arange(0.0, 3.0, 0.01)
    punct = t >= 1.0
    l_in = np.where(punct, (t - 1.0) * 1e-3, np.nan)
    stage = np.column_stack([1e-3 * t, -0.5e-3 * t, 0 * t])            # the stage moves; H is fixed in W
    hole_w = np.array([2e-3, -1e-3])
    tip_w = np.where(punct[:, None], hole_w + np.nan_to_num(l_in)[:, None] * x_t[:2], hole_w + [0.0, 1e-4])
    tip_o = tip_w - stage[:, :2]
    gt_angle = np.where(punct, np.pi / 6, 0.1)
    kinked = punct & (l_in < TIP_OBSERVABLE_LENGTH)
    obs_angle = gt_angle + np.radians(np.where(kinked, 10.0, 0.2))
    zero2 = np.zeros((len(t), 2))
    gt = Series(t, {"tip": tip_o, "tip_angle": gt_angle, "punctured": punct, "exit": zero2, "exit_angle": 0 * t,
                    "force": zero2, "in_contact": punct, "stent": 0 * t})
    true_js = Series(t, {"stage": stage, "joints": np.zeros((len(t), 3))})
    exit_err = np.where(t < 1.5, -0.3e-3, 0.4e-3)                       # [rad] vision's exit angle: -0.3 then +0.4 mrad
    obs = Series(t, {"valid": np.ones(len(t), bool), "tip": tip_o, "tip_angle": obs_angle, "exit_angle": exit_err,
                     "confidence": np.ones(len(t))})
    run = RunData(gt=gt, true_js=true_js, enc_js=true_js, obs=obs)
    got = inserted_length(run, x_t)
    np.testing.assert_allclose(got[punct], l_in[punct], atol=1e-12)
    assert np.all(np.isnan(got[~punct]))
    out = metrics(run, vessel_direction=x_t)
    assert out["vision_tip_angle_rms_rad"] == pytest.approx(np.radians(0.2), rel=1e-9)
    assert out["vision_frames_tip_unobservable"] == int(kinked.sum()) > 0
    want_all = np.sqrt(np.mean(np.radians(np.where(kinked, 10.0, 0.2)) ** 2))
    assert out["vision_tip_angle_rms_all_rad"] == pytest.approx(want_all, rel=1e-9)
    n_first = int(np.sum(t < 1.5))   # 150 frames at 0.3 mrad, 150 at 0.4: RMS sqrt((0.09 + 0.16) / 2) mrad
    assert n_first == 150
    assert out["vision_exit_angle_rms_rad"] == pytest.approx(np.sqrt((0.09 + 0.16) / 2) * 1e-3, rel=1e-9)


def test_repeated_ground_truth_samples_are_not_paired_with_a_newer_stage():
    """Mode I with the tip still in W while the stage moves (tip_O = B_W - stage): a stretch where the world was
    updated from the same (late) joints repeats tip and exit exactly with newer stamps; paired with the true
    stage at those stamps it would read as 60 um of drift.  fresh_ground_truth leaves the repeats out."""
    from ctr_sim.report import RunData, fresh_ground_truth, metrics

    t = np.arange(0.0, 2.0, 0.01)
    stage = np.column_stack([-0.5e-3 * t, -0.2e-3 * t, 0 * t])
    b_w = np.array([3e-3, 1e-3])
    tip_o = b_w - stage[:, :2]
    exit_o = np.tile([1e-3, 0.1e-3], (len(t), 1))
    frozen = (t >= 1.0) & (t < 1.12)                      # 12 repeats of the state at t = 0.99 s
    k0 = np.flatnonzero(frozen)[0] - 1
    tip_o[frozen] = tip_o[k0]
    zero2 = np.zeros((len(t), 2))
    gt = Series(t, {"tip": tip_o, "exit": exit_o, "tip_angle": 0 * t, "exit_angle": 0 * t, "force": zero2,
                    "in_contact": np.zeros(len(t), bool), "punctured": np.zeros(len(t), bool), "stent": 0 * t})
    true_js = Series(t, {"stage": stage, "joints": np.zeros((len(t), 3))})
    state = Series(t, {"mode": np.ones(len(t), int), "fault": np.array([""] * len(t)), "rate": 1000 + 0 * t,
                       "p99": 1e-3 + 0 * t})
    mask = fresh_ground_truth(gt)
    assert not mask[frozen].any() and mask[~frozen].all()
    out = metrics(RunData(gt=gt, true_js=true_js, state=state))
    assert out["mode_orient_tip_drift_m"] < 1e-12
    stale = np.linalg.norm((tip_o + stage[:, :2])[frozen] - b_w, axis=1).max()
    assert stale > 50e-6                                   # what pairing the repeats would have read


def test_a_design_topic_without_messages_is_named(tmp_path):
    """empty_design_topics: every streaming topic of docs/architecture.md's table written once but the microscope's
    images, whose topic is in the bag with no message (the recorder's reader did not match the best-effort writer)."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    from ctr_common.bag import BagWriter
    from ctr_sim.report import DESIGN_STREAM_TOPICS, empty_design_topics

    w = BagWriter(tmp_path / "b")
    raw = serialize_message(Header(frame_id="x"))
    for k, topic in enumerate(DESIGN_STREAM_TOPICS):
        w.add_topic(topic, "std_msgs/msg/Header")
        if topic != "/microscope/image_raw":
            w.write(topic, 1_000_000 + k, raw)
    w.close()
    assert empty_design_topics(tmp_path / "b") == ["/microscope/image_raw"]
    assert empty_design_topics(tmp_path / "b", images=False) == []


def test_advance_lateral_error_and_stage_travel():
    """Mode II for 2 s: the stage moves 0.3 mm across x_T and back (the contact relief's kind of motion) while the
    tip, in W, advances 2 mm along x_T and sways 20 um across it: the lateral error is the sway (not the stage's
    motion, which frame O carries), the stage travel its 0.3 mm excursion."""
    from ctr_sim.report import RunData, metrics

    t = np.arange(0.0, 2.0, 0.01)
    x_t = np.array([np.cos(0.5), np.sin(0.5)])
    n = np.array([-x_t[1], x_t[0]])
    sway = 20e-6 * np.sin(np.pi * t)                       # 0 -> 20 um -> 0
    across = 0.3e-3 * np.sin(np.pi * t / 2.0)              # the stage: 0 -> 0.3 mm at t = 1 s -> 0
    stage = np.column_stack([across * n[0], across * n[1], 0 * t])
    tip_w = np.array([4e-3, -1e-3]) + np.outer(1e-3 * t, x_t) + np.outer(sway, n)
    tip_o = tip_w - stage[:, :2]
    zero2 = np.zeros((len(t), 2))
    gt = Series(t, {"tip": tip_o, "exit": zero2, "tip_angle": 0 * t, "exit_angle": 0 * t, "force": zero2,
                    "in_contact": np.ones(len(t), bool), "punctured": np.ones(len(t), bool), "stent": 0 * t})
    true_js = Series(t, {"stage": stage, "joints": np.zeros((len(t), 3))})
    state = Series(t, {"mode": np.full(len(t), 2), "fault": np.array([""] * len(t)), "rate": 1000 + 0 * t,
                       "p99": 1e-3 + 0 * t})
    out = metrics(RunData(gt=gt, true_js=true_js, state=state), vessel_direction=np.array([*x_t, 0.0]))
    assert out["mode_advance_lateral_error_m"] == pytest.approx(20e-6, rel=1e-3)
    assert out["mode_advance_stage_travel_m"] == pytest.approx(0.3e-3, rel=1e-3)


def test_overforce_figures_time_the_stop_from_each_crossing():
    """Hand-made numbers: the bound |F| + 1.645 sigma of an estimate of 14 mN with sigma 1 mN along it is
    15.645 mN (>= 15 mN), of 12 mN with 1 mN 13.645 mN (below); the feed commands go to zero one tick after the
    first crossing's tick, and a later crossing finds them zero already."""
    from ctr_sim.report import overforce_figures

    ticks = np.arange(0.0, 1.0, 1e-3)
    feed = np.full((ticks.size, 2), 4e-4)
    feed[501:, :] = 0.0
    feed[520:540, 1] = 1e-4          # one of the two feed joints still moving: not stopped
    cov = np.diag([1e-6, 4e-6])
    out = overforce_figures([0.2, 0.5, 0.52], [[0.012, 0.0], [0.014, 0.0], [0.0, 0.014]],
                            [cov, cov, cov], ticks, feed, [[0.0, 0.0], [0.003, -0.004]], 0.015, 1.645)
    assert out["overforce_crossing_t_s"] == pytest.approx(0.5)
    assert out["overforce_crossing_bound_n"] == pytest.approx(0.014 + 1.645e-3)
    # the third estimate: sigma 2 mN along y, bound 17.29 mN; the feed is moving on its tick and stops 20 later
    assert [c for _, _, c in out["overforce_crossings"]] == [1, 20]
    assert out["overforce_stop_cycles"] == 20 and out["overforce_true_max_n"] == pytest.approx(0.005)
    none = overforce_figures([0.2], [[0.012, 0.0]], [cov], ticks, feed, [[0.0, 0.0]], 0.015, 1.645)
    assert np.isnan(none["overforce_crossing_t_s"]) and none["overforce_stop_cycles"] is None
    # the axial load's bound per tick: each rise to the limit from below is a crossing at its tick (here at 0.45 s,
    # 51 ticks before the feed stops, and again at 0.6 s, already stopped); nan and 0 are no estimate
    fb = np.zeros(ticks.size)
    fb[450:470] = 0.016
    fb[470] = np.nan
    fb[600:] = 0.015
    out = overforce_figures([], np.zeros((0, 2)), np.zeros((0, 2, 2)), ticks, feed, [[0.0, 0.0]], 0.015, 1.645,
                            feed_bound=fb)
    assert [(round(t, 6), b, c) for t, b, c in out["overforce_crossings"]] == [(0.45, 0.016, 51), (0.6, 0.015, 0)]


def test_contact_figures_count_a_no_contact_verdict_as_the_force_zero_with_its_band():
    # ADVANCE after the puncture, 4 frames along x (tip angle 0: the normal is +y), true normal loads 0.1, 2, 2, 2 mN:
    # a "no contact" verdict (valid false, band sigma 0.2 mN) on the first holds 0.1 mN; the same verdict at 2 mN
    # true misses the band and is a 100 % error; a valid 1.9 +- 0.1 mN holds 2 mN (5 % error); an invalid estimate
    # with zeros states nothing (a miss, no error counted)
    from ctr_sim.report import RunData, contact_figures

    t = np.array([1.0, 2.0, 3.0, 4.0])
    f_true = np.array([[0.0, 1e-4], [0.0, 2e-3], [0.0, 2e-3], [0.0, 2e-3]])
    gt = Series(t, {"punctured": np.ones(4, bool), "force": f_true, "tip_angle": np.zeros(4), "in_contact": np.ones(4),
                    "tip": np.outer(t, [1e-4, 0.0]), "exit": np.zeros((4, 2))})
    band = lambda s: [0.0, 0.0, 0.0, s ** 2]   # noqa: E731 - variance along +y only [N^2]
    force = Series(t, {"valid": np.array([False, False, True, False]),
                       "force": np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.9e-3], [0.0, 0.0]]),
                       "cov": np.array([band(2e-4), band(2e-4), band(1e-4), [0.0] * 4]),
                       "magnitude": np.array([0.0, 0.0, 1.9e-3, 0.0])})
    out = contact_figures(RunData(gt=gt, force=force), [(2, 0.5, 5.0)])
    assert out["force_contact_frames"]["ADVANCE"] == 4
    assert out["force_band_coverage"]["ADVANCE"] == pytest.approx(2 / 4)
    assert out["force_magnitude_error_p95_rel_by_mode"]["ADVANCE"] == pytest.approx(np.percentile([1.0, 0.05], 95))
    assert out["contact_force_true_max_n"]["ADVANCE"] == pytest.approx(2e-3)
    # normal-component error over the three that state a force: -0.1, -2, -0.1 mN (the invalid zero states none)
    assert out["force_normal_error_rms_n"]["ADVANCE"] == pytest.approx(np.sqrt((0.01 + 4.0 + 0.01) / 3) * 1e-3)


def test_figures_at_the_budgets_speed_divide_by_the_runs_speed_factor_and_the_report_shows_them(tmp_path):
    from ctr_common.proc import BUDGET_REFERENCE_WORK_S
    from ctr_sim.demo import _at_budget_speed
    from ctr_sim.report import write_report

    ref = 4.0 * BUDGET_REFERENCE_WORK_S          # a core four times slower than the budgets' one
    summary = {"cpu_share": {"ctr_controller": 0.2, "ctr_driver": 0.16, "gone": float("nan")}, "cpu_share_total": 1.6,
               "latency_chain_s": {"image_to_observation_arrival": {"p50": 0.01, "p95": 0.04},
                                   "image_to_force_arrival": {"p50": 0.02, "p95": 0.08}},
               "cpu_reference_work_s": {"start": ref * 0.9, "end": ref * 1.1}}
    out = _at_budget_speed(summary)
    assert out["speed_factor"] == pytest.approx(4.0)
    assert out["cpu_share_at_budget_speed"] == pytest.approx({"ctr_controller": 0.05, "ctr_driver": 0.04, "total": 0.4})
    assert out["latency_p95_at_budget_speed_s"] == pytest.approx({"image_to_observation_arrival": 0.01,
                                                                  "image_to_force_arrival": 0.02})
    assert _at_budget_speed({"cpu_reference_work_s": {"start": float("nan")}}) == {}
    text = write_report(tmp_path, {**summary, **out}, []).read_text()
    assert "4.00 x slower" in text and "ctr_controller 0.050" in text and "image_to_force_arrival 20.0 ms" in text
