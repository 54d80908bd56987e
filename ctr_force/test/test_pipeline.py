"""ctr_force.pipeline against wires built independently with ctr_kinematics.beam: the model the procedure's phase
selects, the reason it states, the through-hole fit with vision's inserted length as a measurement, and the
configuration's checks.  No ROS."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

for _name in ("ctr_force",):  # pytest importlib-mode placeholders shadow the real packages
    if _name in sys.modules and not hasattr(sys.modules[_name], "__path__"):
        del sys.modules[_name]

from ctr_common.inputs import MODE_ADVANCE, MODE_ORIENT, Observation  # noqa: E402
from ctr_force.pipeline import ForceConfig, ForcePipeline  # noqa: E402
from ctr_kinematics.beam import solve_cantilever  # noqa: E402
from ctr_kinematics.stent_robot import StentRobot  # noqa: E402

EI = StentRobot.from_yaml().wire_EI
A = np.array([1.0e-3, 0.2e-3])     # the exit A in frame O [m]
TH1 = 0.3                          # the exit angle [rad]


def _rot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def through_hole(s_h, l_in, rel, kink, noise=1e-6, seed=0):
    """The wire as ctr_sim.world has it in the vessel: the exact cantilever A..H of length s_h loaded transversely
    at H (n = tan rel), then l_in straight beyond H, turned ``kink`` [rad] from the cantilever's end; 20 um point
    spacing, ``noise`` [m] per coordinate.  Returns (points in frame O, H in frame O, F in frame O [N])."""
    cant = solve_cantilever(s_h, EI, rel, math.tan(rel))
    _, x, y = cant.shape(np.append(np.arange(20e-6, s_h, 20e-6), s_h))
    body = np.column_stack([x, y])
    u = np.array([math.cos(rel + kink), math.sin(rel + kink)])
    pts = np.vstack([[0.0, 0.0], body, body[-1] + np.outer(np.arange(20e-6, l_in + 1e-12, 20e-6), u)])
    pts = pts + np.random.default_rng(seed).normal(0.0, noise, pts.shape)
    r = _rot(TH1)
    return A + pts @ r.T, A + r @ body[-1], r @ cant.force


def observation(pts, tip_angle, hole=None, inserted_length=None):
    return Observation(stamp=1.0, valid=True, confidence=1.0, exit=pts[0], tip=pts[-1], exit_angle=TH1,
                       tip_angle=tip_angle, centerline=pts, hole=hole, inserted_length=inserted_length)


def pipeline(**kw):
    base = dict(prior="none", prior_in_vessel="hole", hole_friction=0.1, through_hole="every_frame")
    base.update(kw)
    return ForcePipeline(ForceConfig(EI=EI, **base))


def test_fed_on_in_advance_the_through_hole_model_reads_the_hole_load():
    """Mode II: 1.5 mm cantilever, 2 mm fed on with a 1 deg kink, vision's hole 25 um off: |F| within 8 %, the
    direction within 3 deg, l_in within 60 um, and the reason names the model; the same wire outside the vessel
    goes to seed 000's whole-wire model, which reads the load 40 % off or more (why the vessel needs its own)."""
    s_h, l_in, rel, kink = 1.5e-3, 2.0e-3, 0.1, math.radians(1.0)
    pts, hole, f_true = through_hole(s_h, l_in, rel, kink)
    ob = observation(pts, TH1 + rel + kink, hole=hole, inserted_length=l_in - 25e-6)
    out = pipeline().estimate(ob, s_h + l_in, MODE_ADVANCE)
    assert out.valid and out.reason == "through hole"
    assert abs(out.magnitude / np.linalg.norm(f_true) - 1.0) <= 0.08
    cosang = out.force @ f_true / (np.linalg.norm(out.force) * np.linalg.norm(f_true))
    assert math.degrees(math.acos(min(cosang, 1.0))) <= 3.0
    assert abs(out.inserted_length - l_in) <= 60e-6
    assert np.all(np.linalg.eigvalsh(out.covariance) > 0.0)
    whole = pipeline().estimate(ob, s_h + l_in, None)
    assert whole.reason == "whole wire" or not whole.valid
    if whole.valid:
        assert abs(whole.magnitude / np.linalg.norm(f_true) - 1.0) > 0.4


def test_a_seated_tip_vision_saw_no_hole_of_is_not_read_as_fed_on():
    """The procedure's start of mode I / II: a 1.5 mm wire, its tip 0.08 mm through the hole, too short a straight
    part for vision's kinked fit (no hole in the observation; the fit then takes l_in ~ N(0, unseen_inserted_std^2),
    which on the harness's rendered frames kept H from sliding 0.6 mm back with twice the load): |F| within 15 %
    and l_in below 0.3 mm."""
    s_h, l_in, rel, kink = 1.49e-3, 0.08e-3, 0.12, math.radians(2.0)
    pts, _, f_true = through_hole(s_h, l_in, rel, kink, noise=3e-6, seed=2)
    out = pipeline().estimate(observation(pts, TH1 + rel + kink), s_h + l_in, MODE_ORIENT)
    assert out.valid and out.reason == "through hole"
    assert abs(out.magnitude / np.linalg.norm(f_true) - 1.0) <= 0.15, (out.magnitude, np.linalg.norm(f_true))
    assert out.inserted_length <= 0.3e-3


def test_the_tracked_inserted_length_follows_the_feed_and_never_goes_negative():
    """Frame to frame without vision's hole the fit starts from the last l_in plus the feed; a retraction past the
    hole (the hint below zero) is no error."""
    s_h, l_in, rel, kink = 1.5e-3, 1.0e-3, 0.1, math.radians(2.0)
    pts, hole, _ = through_hole(s_h, l_in, rel, kink)
    p = pipeline()
    first = p.estimate(observation(pts, TH1 + rel + kink, hole=hole, inserted_length=l_in), s_h + l_in, MODE_ADVANCE)
    assert first.valid
    short, _, _ = through_hole(s_h, 0.04e-3, rel, kink)
    again = p.estimate(observation(short, TH1 + rel + kink), s_h - 0.2e-3, MODE_ADVANCE)  # retracted past H
    assert again.reason == "through hole" or not again.valid
    assert "ValueError" not in " ".join(p.failures)


def test_a_kink_vision_sees_off_the_track_is_taken_only_after_track_reset_frames_in_a_row():
    """The hole is fixed in the tissue, so l_in follows the feed; a kink vision reports 1 mm off the track (the
    stent's end, in the demo's stent push) is its error for track_reset - 1 frames in a row (the fit stays on the
    track, the true l_in), and is taken on the track_reset-th (a track that has gone wrong is given up); a frame
    without vision's hole in between starts the count again, and so does a kink that moves along the wire as
    the wire stands still (not one fixed hole)."""
    s_h, l_in, rel, kink = 1.5e-3, 1.0e-3, 0.1, math.radians(2.0)
    pts, hole, _ = through_hole(s_h, l_in, rel, kink)
    p = pipeline()
    n = p.cfg.track_reset
    assert n >= 2
    on = observation(pts, TH1 + rel + kink, hole=hole, inserted_length=l_in)
    off = observation(pts, TH1 + rel + kink, hole=hole, inserted_length=l_in - 1.0e-3 + 0.2e-3)
    assert p.estimate(on, s_h + l_in, MODE_ADVANCE).valid
    for _ in range(n - 1):
        out = p.estimate(off, s_h + l_in, MODE_ADVANCE)
        assert abs(out.inserted_length - l_in) <= 60e-6
    assert p.estimate(observation(pts, TH1 + rel + kink), s_h + l_in, MODE_ADVANCE).valid   # no hole seen
    for _ in range(n - 1):
        assert abs(p.estimate(off, s_h + l_in, MODE_ADVANCE).inserted_length - l_in) <= 60e-6
    taken = p.estimate(off, s_h + l_in, MODE_ADVANCE)
    assert abs(taken.inserted_length - (l_in - 0.8e-3)) <= 60e-6
    assert p.failures.get("vision's inserted length off the track") == 2 * (n - 1) + 1
    # a kink that moves along the wire while the wire stands still (the stent's end pushed along it, 0.05 mm a
    # frame) is no hole: never taken, however long it lasts
    p = pipeline()
    assert p.estimate(on, s_h + l_in, MODE_ADVANCE).valid
    for k in range(3 * n):
        moving = observation(pts, TH1 + rel + kink, hole=hole, inserted_length=0.2e-3 + 0.05e-3 * (k % 10))
        assert abs(p.estimate(moving, s_h + l_in, MODE_ADVANCE).inserted_length - l_in) <= 60e-6, k


def test_invalid_inputs_and_a_bad_configuration_are_refused_with_their_reason():
    p = pipeline()
    assert p.estimate(Observation(stamp=1.0, valid=False), 1e-3, None).reason == "observation invalid"
    pts, _, _ = through_hole(1.5e-3, 0.5e-3, 0.1, 0.02)
    bad = p.estimate(observation(pts, 0.5), -1.0, MODE_ADVANCE)
    assert not bad.valid and "length" in bad.reason
    for kw in (dict(through_hole="prefer"), dict(prior="magic"), dict(prior_nodes=2), dict(hole_friction=-0.1),
               dict(unseen_inserted_std=0.0), dict(inserted_length_std=math.nan)):
        with pytest.raises(ValueError):
            pipeline(**kw)
    with pytest.raises(ValueError, match="unknown"):
        ForceConfig.from_parameters({"thru_hole": "off"}, EI)
    with pytest.raises(ValueError, match="EI"):
        ForceConfig(EI=0.0)


def test_a_no_contact_verdict_carries_the_band_it_was_judged_in():
    """A straight wire (no load) in mode I: "no contact", a known zero force, whose covariance is the normal load's
    variance along the wire's normal at its end (frame O: the wire runs along TH1, so the normal is (-sin, cos) of
    it) and nothing across.  Its std against the small-deflection closed form: a transverse tip load F bends the
    cantilever to y(s) = F (L s^2 / 2 - s^3 / 6) / EI with tip angle F L^2 / (2 EI), so with the noise the fit
    assumes (sensing.NoiseStd: sigma_c per centreline point, sigma_t at the tip, sigma_a on the tip angle) the
    least-squares std of F is 1 / sqrt(sum (dy_i/dF)^2 / sigma_c^2 + (dy_L/dF)^2 / sigma_t^2 + (L^2 / 2EI)^2 /
    sigma_a^2), widened by (1 + contact_sigma / 1.96) so that the band holds the loads the verdict admits: within
    25 %."""
    from ctr_force.sensing import NoiseStd

    ns, length = NoiseStd(), 1.9e-3
    nu = np.array([-math.sin(TH1), math.cos(TH1)])
    pts, _, _ = through_hole(length, 0.0, 1e-9, 0.0, noise=0.2e-6)
    out = pipeline().estimate(observation(pts, TH1), length, MODE_ORIENT)
    assert not out.valid and out.free and "no contact" in out.reason
    assert np.allclose(out.force, 0.0)
    w, v = np.linalg.eigh(out.covariance)
    assert w[0] <= 1e-9 * w[1] and w[1] > 0.0                # rank one ...
    assert abs(abs(v[:, 1] @ nu) - 1.0) < 1e-3                # ... along the wire's normal at its end
    s = np.linalg.norm(pts[1:-1] - pts[0], axis=1)            # the centreline points' arc lengths (straight wire)
    dy = (length * s ** 2 / 2 - s ** 3 / 6) / EI
    info = np.sum(dy ** 2) / ns.centerline ** 2 + (length ** 3 / (3 * EI)) ** 2 / ns.tip ** 2 \
        + (length ** 2 / (2 * EI)) ** 2 / ns.tip_angle ** 2
    ratio = math.sqrt(w[1]) * math.sqrt(info) / (1.0 + pipeline().cfg.contact_sigma / 1.96)
    assert 0.75 <= ratio <= 1.25, ratio


def test_force_node_yaml_states_every_pipeline_default_to_the_last_digit():
    """config/force_node.yaml holds each of PARAMETERS' defaults exactly (value and type).  The suite starts the
    node with suite.yaml only, so the node runs these defaults, while ctr_sim.closed_loop builds its pipeline from
    this file: a rounded value here (0.0087266 for 0.5 deg) made the harness's estimates differ from the node's
    (tests/test_pipeline_equivalence.py)."""
    import yaml

    from ctr_force.pipeline import PARAMETERS

    path = Path(__file__).resolve().parents[1] / "config" / "force_node.yaml"
    stated = yaml.safe_load(path.read_text())["force_node"]["ros__parameters"]
    wrong = {k: (stated.get(k, "missing"), default) for k, (default, _) in PARAMETERS.items()
             if k not in stated or stated[k] != default or type(stated[k]) is not type(default)}
    assert not wrong, f"force_node.yaml vs the node's defaults: {wrong}"


def test_the_exit_angle_track_follows_the_bore_deficit_and_keeps_out_vision_jumps():
    """ExitAngleTrack on a mode I turn and a mode II stretch, the true exit angle by the bore deficit's own law
    (seed 000 Sec. 6.1, as ctr_sim.world has it: theta_L1 - g min(phi, theta_L1) with g = 0.5, phi = 0.09 rad: the
    wire lags the tube's first 90 mrad of turn by half):  the angle tube turns 0.5 rad in 100 frames, then stands
    for 100.  Vision: the truth plus 4 mrad of noise, a 40 mrad jump every 15th frame and, with the tube still, 28
    mrad off for 50 frames in a row (what a recorded demo showed).  The track's RMS error stays below vision's
    noise while the tube turns (a frame's turn, 5 mrad here, is what it cannot tell from noise: the deficit's lag
    must not cost more) and below 0.6 of it with the tube still; it never follows a jump (at most 12 mrad off
    anywhere, 5 mrad in the long one; reacquire set beyond it), and the frames it did not take are the jumps."""
    from ctr_force.pipeline import ExitAngleTrack

    r_i = StentRobot.from_yaml().angle_tube_radius
    theta1 = np.concatenate([np.linspace(0.0, 0.5, 100), np.full(100, 0.5)])
    truth = theta1 - 0.5 * np.minimum(0.09, theta1)
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 4e-3, theta1.size)
    jump = np.zeros(theta1.size)
    jump[7::15] = 0.040
    jump[140:190] = 0.028
    track = ExitAngleTrack(r_i, 0.015, 0.25, reacquire=60)   # (the long jump is not to be taken again here)
    track.follow(truth[0] + noise[0], theta1[0] * r_i)
    out, taken = [], []
    for k in range(1, theta1.size):
        a, status = track.update(truth[k] + noise[k] + jump[k], theta1[k] * r_i)
        out.append(a)
        taken.append(status == "taken")
    err = np.array(out) - truth[1:]
    clean = jump[1:] == 0
    rms = lambda x, sel: float(np.sqrt(np.mean(x[sel] ** 2)))   # noqa: E731
    turning = np.arange(1, theta1.size) < 100
    assert rms(err, clean & turning) < rms(noise[1:], clean & turning)
    assert rms(err, clean & ~turning) < 0.6 * rms(noise[1:], clean & ~turning)
    assert np.max(np.abs(err)) < 12e-3 and np.max(np.abs(err[139:189])) < 5e-3
    assert not np.any(np.array(taken)[~clean])


def test_the_exit_angle_track_takes_visions_again_when_the_wire_moved_in_the_bore():
    """The wire snaps 30 mrad across the bore's clearance with the angle tube still (the rod world's inner pair does),
    vision sees it with 2 mrad of noise: the first reacquire - 1 = 4 frames are off the track, the 5th is taken as
    vision has it, and from then on the track follows the new angle within the noise.  Frames off by departures that
    disagree (jumps both ways) are never taken."""
    from ctr_force.pipeline import ExitAngleTrack

    track = ExitAngleTrack(9.5e-3, 0.015, 0.25, reacquire=5)
    track.follow(0.40, 4.0e-3)
    rng = np.random.default_rng(5)
    status = [track.update(0.43 + rng.normal(0.0, 2e-3), 4.0e-3) for _ in range(12)]
    assert [s for _, s in status[:5]] == ["off"] * 4 + ["reacquired"]
    assert all(s == "taken" for _, s in status[5:]) and abs(status[-1][0] - 0.43) < 3e-3
    track.follow(0.40, 4.0e-3)
    status = [track.update(0.40 + (0.03 if k % 2 else -0.03), 4.0e-3)[1] for k in range(12)]
    assert set(status) == {"off"}


def test_in_the_vessel_a_jump_of_visions_exit_angle_is_replaced_by_the_angle_tubes_track():
    """Mode II, the wire of test_fed_on_in_advance... (1.5 mm cantilever loaded at the hole, 2 mm fed on): three
    frames with the true exit angle, then one whose exit angle vision has 30 mrad off, the angle tube still.
    Without the angle tube's joint the estimate of that frame reads the load 30 % off or more; with it, that frame
    gives no estimate, saying why, and is counted; the next clean frame reads the load as before (within 2 %)."""
    r_i = StentRobot.from_yaml().angle_tube_radius
    s_h, l_in, rel, kink = 1.5e-3, 2.0e-3, 0.1, math.radians(1.0)
    pts, hole, f_true = through_hole(s_h, l_in, rel, kink)
    clean = observation(pts, TH1 + rel + kink, hole=hole, inserted_length=l_in)
    off = Observation(**{**clean.__dict__, "exit_angle": TH1 + 0.030})
    l_i = 4.0e-3
    results = {}
    for with_track in (False, True):
        pipe = pipeline(angle_tube_radius=r_i)
        joint = l_i if with_track else None
        for _ in range(3):
            ref = pipe.estimate(clean, s_h + l_in, MODE_ADVANCE, joint)
        bad = pipe.estimate(off, s_h + l_in, MODE_ADVANCE, joint)
        results[with_track] = (ref, bad, pipe.estimate(clean, s_h + l_in, MODE_ADVANCE, joint), pipe.counts)
    ref, bad, _, counts = results[False]
    assert ref.valid and abs(ref.magnitude / np.linalg.norm(f_true) - 1.0) <= 0.08
    assert not bad.valid or abs(bad.magnitude / ref.magnitude - 1.0) >= 0.3
    assert counts["exit_angle_off_track"] == 0
    ref, bad, after, counts = results[True]
    assert not bad.valid and not bad.free and "off the angle tube's track" in bad.reason
    assert after.valid and abs(after.magnitude / ref.magnitude - 1.0) <= 0.02
    assert counts["exit_angle_off_track"] == 1


def test_the_exit_angle_track_starts_afresh_in_the_vessel():
    """Out of the vessel vision fits another model (a load along the wire allowed), whose exit angle can lie 20 mrad
    from the in-vessel fit's: an IDLE frame 20 mrad off, then the same wire in mode II with the angle tube still,
    gives a valid estimate (the track starts on the first in-vessel frame), and the next frame 20 mrad off that is
    not used."""
    r_i = StentRobot.from_yaml().angle_tube_radius
    s_h, l_in, rel, kink = 1.5e-3, 2.0e-3, 0.1, math.radians(1.0)
    pts, hole, _ = through_hole(s_h, l_in, rel, kink)
    clean = observation(pts, TH1 + rel + kink, hole=hole, inserted_length=l_in)
    off = Observation(**{**clean.__dict__, "exit_angle": TH1 + 0.020})
    pipe = pipeline(angle_tube_radius=r_i)
    pipe.estimate(off, s_h + l_in, None, 4.0e-3)
    first = pipe.estimate(clean, s_h + l_in, MODE_ADVANCE, 4.0e-3)
    assert first.valid and pipe.counts["exit_angle_off_track"] == 0
    assert not pipe.estimate(off, s_h + l_in, MODE_ADVANCE, 4.0e-3).valid
    assert pipe.counts["exit_angle_off_track"] == 1
