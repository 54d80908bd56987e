"""ctr_force.sensing.estimate_force_through_hole: a wire loaded at a hole H with a straight part beyond it.
Truth from ctr_kinematics.beam's closed-form cantilever (independent of the fitted model), the straight part
drawn along a direction kinked from the cantilever's end, as ctr_sim.world models the wire in the vessel."""
import math

import numpy as np
import pytest

from ctr_force import sensing
from ctr_kinematics.beam import solve_cantilever
from synthetic_wires import through_hole_wire

LENGTH = 2.0e-3                              # [m] the wire's free length (A to its end B)
EI = 57.85e9 * math.pi * (0.07e-3) ** 4 / 64
NOISE = sensing.NoiseStd(centerline=5e-6, tip_angle=math.radians(0.5), tip=10e-6)
REL_H, N = 0.25, 0.3                         # the cantilever's relative angle at H [rad], load direction


def observed(l_in, kink, rng, spacing=20e-6):
    """Centreline A..B every ``spacing`` [m] (the segmenter's ~1 px), with noise: the cantilever of length
    LENGTH - l_in, then l_in straight along the cantilever's end direction turned by ``kink`` [rad]."""
    return through_hole_wire(LENGTH - l_in, l_in, EI, REL_H, N, kink, spacing, NOISE, rng)


@pytest.mark.parametrize("l_in", [0.3e-3, 0.8e-3])
def test_the_load_at_the_hole_and_the_inserted_length_are_recovered(l_in):
    runs, covered, plain_ok, l_err = 10, 0, 0, []
    for seed in range(runs):
        theta, tip, cl, fn_true, cant = observed(l_in, math.radians(-8.0), np.random.default_rng(200 + seed))
        plain = sensing.estimate_force(LENGTH, EI, theta, tip=tip, centerline=cl, noise_std=NOISE)
        plain_ok += plain.valid and abs(plain.normal_force - fn_true) <= 3.0 * plain.normal_force_std
        res = sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE)
        e = res.estimate
        assert e.valid, e.reason
        l_err.append(abs(res.inserted_length - l_in))
        sd = math.sqrt(e.normal_force_std ** 2 + res.normal_force_var_length)   # with l_in's own uncertainty
        covered += abs(e.normal_force - fn_true) <= 3.0 * sd
        if seed == 0:
            print(f"\nl_in {l_in * 1e3:.2f} mm: whole-wire fit valid {plain.valid} ({plain.reason[:60]}); "
                  f"through the hole: l_in {res.inserted_length * 1e3:.3f} mm, F_normal "
                  f"{e.normal_force * 1e3:.3f} +- {e.normal_force_std * 1e3:.3f} mN, truth {fn_true * 1e3:.3f} mN")
    assert plain_ok == 0              # the tip-loaded model of the whole wire cannot explain it
    # measured over seeds 200-219: l_in error std 54-59 um (~3 px), largest 192 um; F_normal within 3 std in
    # 85-90 % (l_in's stated std understates its spread about 2.5x: the objective steps from point to point)
    assert np.mean(l_err) <= 80e-6 and max(l_err) <= 250e-6
    assert covered >= 0.8 * runs


def test_a_wire_loaded_at_its_tip_gives_no_inserted_part():
    theta, tip, cl, fn_true, _ = observed(0.0, 0.0, np.random.default_rng(7))
    res = sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE)
    # a tip-loaded wire's end is nearly straight (no moment at the tip): some l_in is as good; the force holds
    sd = math.sqrt(res.estimate.normal_force_std ** 2 + res.normal_force_var_length)
    assert res.estimate.valid and res.inserted_length <= 0.3e-3
    assert res.estimate.normal_force == pytest.approx(fn_true, abs=3.0 * sd)


def test_a_callable_prior_gets_the_angle_at_the_hole():
    theta, tip, cl, _, _ = observed(0.5e-3, math.radians(-8.0), np.random.default_rng(3))
    seen = []

    def prior(th_h):
        seen.append(th_h)
        return None

    sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE, prior=prior)
    # the final estimate's prior: the chord angle before H is the cantilever's end direction (REL_H), not the
    # straight part's (8 deg off); the search asked before it (a None prior gives its direction term nothing)
    assert len(seen) >= 1 and seen[-1] == pytest.approx(REL_H, abs=math.radians(3.0))


def test_the_hole_is_found_on_a_wire_fed_on_far_under_the_hole_prior():
    """The procedure's mode II: a 1.5 mm cantilever loaded transversely at H (n = tan of its end angle), then
    1-3 mm fed straight on into the channel, kinked only 1 deg.  Shape alone, a cantilever ending beyond H and
    loaded along the straight part explains the points as well; the hole prior's direction term in the search
    rules it out.  Measured, 4 seeds x 3 lengths: |F| -15 to +1 %, l_in -0.20 to 0 mm; before the term -61 to
    +6 %, l_in up to 1.38 mm short."""
    s_h, rel, kink = 1.5e-3, 0.1, math.radians(1.0)
    cant = solve_cantilever(s_h, EI, rel, math.tan(rel))
    _, x, y = cant.shape(np.append(np.arange(20e-6, s_h, 20e-6), s_h))
    body = np.column_stack([x, y])
    u = np.array([math.cos(rel + kink), math.sin(rel + kink)])
    prior = lambda th: ("contact", np.array([-math.sin(th), math.cos(th)]), 0.1)  # noqa: E731
    f_err, l_err = [], []
    for l_in in (1e-3, 2e-3, 3e-3):
        for seed in range(4):
            rng = np.random.default_rng(seed)
            pts = np.vstack([body, body[-1] + np.outer(np.arange(20e-6, l_in + 1e-12, 20e-6), u)])
            pts = pts + rng.normal(0.0, 1e-6, pts.shape)      # vision's ~0.05 px (the stated std stays 5 um)
            res = sensing.estimate_force_through_hole(s_h + l_in, EI, rel + kink, pts[-1].copy(), pts[:-1],
                                                      noise_std=NOISE, prior=prior, prior_nodes=9)
            assert res.estimate.valid, res.estimate.reason
            f_err.append(res.estimate.prior_magnitude.mean / np.linalg.norm(cant.force) - 1.0)
            l_err.append(res.inserted_length - l_in)
    print(f"\n|F| relative errors {np.round(f_err, 3).tolist()}, "
          f"l_in errors [mm] {np.round(np.array(l_err) * 1e3, 2).tolist()}")
    assert np.mean(np.abs(f_err)) <= 0.08 and np.max(np.abs(f_err)) <= 0.25
    assert np.max(np.abs(l_err)) <= 0.3e-3


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="needs the tip and the centerline"):
        sensing.estimate_force_through_hole(LENGTH, EI, 0.1, None, None)
    with pytest.raises(ValueError, match="min_loaded_fraction"):
        sensing.estimate_force_through_hole(LENGTH, EI, 0.1, np.zeros(2), np.zeros((5, 2)), min_loaded_fraction=0)
    with pytest.raises(ValueError, match="non-finite"):
        sensing.estimate_force_through_hole(LENGTH, EI, math.nan, np.zeros(2), np.ones((5, 2)))


def test_an_inserted_length_hint_narrows_the_search_and_a_wrong_one_falls_back():
    """inserted_hint: about the true l_in the narrowed search finds what the whole-range search finds; a hint
    0.5 mm off puts the window's minimum on its edge, and the whole range is searched again."""
    theta, tip, cl, fn_true, _ = observed(0.8e-3, math.radians(-8.0), np.random.default_rng(11))
    full = sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE)
    near = sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE, inserted_hint=0.85e-3)
    off = sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE, inserted_hint=0.3e-3)
    assert abs(full.inserted_length - 0.8e-3) <= 250e-6         # the truth, as the first test bounds it
    assert near.inserted_length == pytest.approx(full.inserted_length, abs=10e-6)
    assert near.estimate.normal_force == pytest.approx(full.estimate.normal_force, rel=0.01)
    assert off.inserted_length == pytest.approx(full.inserted_length, abs=10e-6)
