"""ctr_force.hole_fit.estimate_force_in_vessel: the load at the hole H as one Gauss-Newton fit of (theta_h, n, l_in,
beta).  Truth from ctr_kinematics.beam's closed-form cantilever (independent of the fitted model,
ctr_kinematics.elastica),
the straight part drawn along a direction kinked from the cantilever's end, as ctr_sim.world models the wire in the
vessel: the construction of test_through_hole.py (observed below is its ``observed``, with a noise switch).  The
search over fits (sensing.estimate_force_through_hole) is the second, independent method on the same frames."""
import math

import numpy as np
import pytest

from ctr_force import hole_fit, sensing
from ctr_kinematics.beam import solve_cantilever
from synthetic_wires import through_hole_wire

LENGTH = 2.0e-3                              # [m] the wire's free length (A to its end B)
EI = 57.85e9 * math.pi * (0.07e-3) ** 4 / 64
NOISE = sensing.NoiseStd(centerline=5e-6, tip_angle=math.radians(0.5), tip=10e-6)
REL_H, N = 0.25, 0.3                         # the cantilever's relative angle at H [rad], load direction
KINK = math.radians(-8.0)


def observed(l_in, kink, rng, spacing=20e-6, noise=True):
    """Centreline A..B every ``spacing`` [m] (the segmenter's ~1 px), with noise: the cantilever of length
    LENGTH - l_in, then l_in straight along the cantilever's end direction turned by ``kink`` [rad]."""
    return through_hole_wire(LENGTH - l_in, l_in, EI, REL_H, N, kink, spacing, NOISE if noise else None, rng)


def hole_prior(th):
    """The force node's hole prior (force_node._prior, prior_in_vessel = hole): the friction cone (mu = 0.1) about
    the wire's normal at H, on the side it is bent to."""
    side = math.copysign(1.0, th)
    return ("contact", side * np.array([-math.sin(th), math.cos(th)]), 0.1)


def fit(theta, tip, cl, **kw):
    return hole_fit.estimate_force_in_vessel(LENGTH, EI, theta, tip, cl, noise_std=NOISE, **kw)


@pytest.mark.parametrize("l_in", [0.3e-3, 0.8e-3])
@pytest.mark.parametrize("with_prior", [False, True])
def test_a_noise_free_wire_is_recovered_exactly(l_in, with_prior):
    theta, tip, cl, fn_true, cant = observed(l_in, KINK, None, noise=False)
    # a prior centred on the true load direction (a fixed cone about it) leaves the exact solution in place
    prior = ("contact", cant.force / np.linalg.norm(cant.force), 0.1) if with_prior else None
    res = fit(theta, tip, cl, prior=prior, chi_tol=1e-14)
    e = res.estimate
    assert res.converged and e.valid, e.reason
    assert res.inserted_length == pytest.approx(l_in, abs=1e-8)          # 10 nm
    assert res.loaded_length == pytest.approx(LENGTH - l_in, abs=1e-8)
    assert e.tip_angle == pytest.approx(REL_H, abs=1e-7)
    assert res.straight_angle == pytest.approx(REL_H + KINK, abs=1e-7)
    assert e.n == pytest.approx(N, abs=1e-5)
    np.testing.assert_allclose(e.force, cant.force, rtol=1e-5)
    assert e.normal_force == pytest.approx(fn_true, rel=1e-6)
    assert e.magnitude == pytest.approx(cant.magnitude, rel=1e-5)
    assert res.chi2 < 1e-6 and res.prior_active == with_prior


def test_the_mode_ii_wire_fed_on_far_is_exact_without_noise_under_the_hole_prior():
    """A 1.5 mm cantilever loaded transversely at H (n = tan of its end angle: the centre of the hole prior's cone),
    then 2 mm fed on kinked 1 deg (test_through_hole.py's mode II wire)."""
    s_h, rel, kink, l_in = 1.5e-3, 0.1, math.radians(1.0), 2e-3
    cant = solve_cantilever(s_h, EI, rel, math.tan(rel))
    _, x, y = cant.shape(np.append(np.arange(20e-6, s_h, 20e-6), s_h))
    body = np.column_stack([x, y])
    u = np.array([math.cos(rel + kink), math.sin(rel + kink)])
    pts = np.vstack([body, body[-1] + np.outer(np.arange(20e-6, l_in + 1e-12, 20e-6), u)])
    res = hole_fit.estimate_force_in_vessel(s_h + l_in, EI, rel + kink, pts[-1].copy(), pts[:-1], noise_std=NOISE,
                                            prior=hole_prior, chi_tol=1e-14)
    assert res.converged and res.estimate.valid, res.estimate.reason
    assert res.inserted_length == pytest.approx(l_in, abs=1e-7)
    np.testing.assert_allclose(res.estimate.force, cant.force, rtol=1e-5)
    assert res.prior_chi2 < 1e-8


@pytest.mark.parametrize("l_in", [0.3e-3, 0.8e-3])
def test_noisy_wires_give_l_in_and_the_force_within_their_stated_uncertainty(l_in):
    """10 noisy wires each (seeds 200-209, test_through_hole.py's): l_in within 3 of its stated std, the normal
    force within 3 of its std with l_in's share; under the hole prior |F| and its direction against the truth.
    Measured: l_in and F_normal within 2.1 std; |F| 1-2.5 % (mean), 4 % at most; direction within 2.7 deg."""
    l_z, f_z, mag_err, dir_err = [], [], [], []
    for seed in range(10):
        theta, tip, cl, fn_true, cant = observed(l_in, KINK, np.random.default_rng(200 + seed))
        for prior in (None, hole_prior):
            res = fit(theta, tip, cl, prior=prior)
            e = res.estimate
            assert res.converged and e.valid, e.reason
            assert math.isclose(res.normal_force_std_total ** 2, e.normal_force_std ** 2 + res.normal_force_var_length,
                                rel_tol=1e-9)
            l_z.append((res.inserted_length - l_in) / res.inserted_length_std)
            f_z.append((e.normal_force - fn_true) / res.normal_force_std_total)
            if prior is not None:
                assert e.prior_magnitude is not None and e.prior_magnitude.mean == pytest.approx(e.magnitude)
                mag_err.append(e.magnitude / cant.magnitude - 1.0)
                dir_err.append(math.degrees(math.atan2(e.force[1], e.force[0])
                                            - math.atan2(cant.force[1], cant.force[0])))
    print(f"\nl_in {l_in * 1e3:.1f} mm: |z| of l_in max {np.max(np.abs(l_z)):.2f}, of F_normal max "
          f"{np.max(np.abs(f_z)):.2f}; hole prior: |F| error mean {np.mean(np.abs(mag_err)):.3f} max "
          f"{np.max(np.abs(mag_err)):.3f}, direction max {np.max(np.abs(dir_err)):.2f} deg")
    assert np.max(np.abs(l_z)) <= 3.0 and np.max(np.abs(f_z)) <= 3.0
    assert np.mean(np.abs(mag_err)) <= 0.04 and np.max(np.abs(mag_err)) <= 0.08
    assert np.max(np.abs(dir_err)) <= 5.0          # the cone's half width is atan(0.1) = 5.7 deg


def test_it_agrees_with_the_search_over_fits():
    """The second method, sensing.estimate_force_through_hole (a 1-D search of l_in over cantilever fits), on the
    same 24 frames (12 wires, with and without the hole prior): where the search's answer is valid, the same normal
    force within 3 of the combined std and the same inserted length within the search's own error (its l_in
    errors have a std of 55-60 um here, test_through_hole.py) in most frames; where they differ, the fit is the
    one nearer the truth.  Measured: the search invalid on 2 frames (chi^2 too large, where it found l_in 0.2-0.3
    mm short: wrong minima of its 1-D objective), valid and 0.17 mm / 46 % off on 1 more (a wrong minimum it does
    not flag); on the other 21, l_in within 100 um and F_normal within 1.9 std."""
    agree, differ, compared = [], 0, 0
    for l_in in (0.3e-3, 0.8e-3):
        for seed in range(6):
            theta, tip, cl, fn_true, _ = observed(l_in, KINK, np.random.default_rng(300 + seed))
            for prior in (None, hole_prior):
                new = fit(theta, tip, cl, prior=prior)
                old = sensing.estimate_force_through_hole(LENGTH, EI, theta, tip, cl, noise_std=NOISE, prior=prior)
                assert new.estimate.valid, new.estimate.reason
                if not old.estimate.valid:
                    continue
                compared += 1
                sd_old = math.sqrt(old.estimate.normal_force_std ** 2 + old.normal_force_var_length)
                z = (new.estimate.normal_force - old.estimate.normal_force) / math.hypot(sd_old,
                                                                                       new.normal_force_std_total)
                dl = new.inserted_length - old.inserted_length
                if abs(z) <= 3.0 and abs(dl) <= 150e-6:
                    agree.append((dl, z))
                else:
                    differ += 1
                    assert abs(new.estimate.normal_force - fn_true) < abs(old.estimate.normal_force - fn_true)
                    assert abs(new.inserted_length - l_in) < abs(old.inserted_length - l_in)
    dl, z = np.array(agree).T
    print(f"\nagainst the search: {compared} of 24 frames valid there, {len(agree)} agree (l_in within "
          f"{np.max(np.abs(dl)) * 1e6:.0f} um, F_normal within {np.max(np.abs(z)):.2f} std), {differ} differ")
    assert compared >= 20 and len(agree) >= 0.85 * compared


@pytest.mark.parametrize("with_prior", [False, True])
def test_the_stated_uncertainty_matches_a_monte_carlo(with_prior):
    """200 noise draws of one wire (0.8 mm inserted): the empirical std of the normal force and of l_in against the
    stated ones (the marginal normal-force std, l_in's share included; l_in's std from the normal matrix).
    Measured: 1.04 / 1.08 (normal force, without / with the hole prior), 1.13 / 1.09 (l_in: the hard assignment of
    points to the two parts adds a little that the normal matrix does not know of)."""
    l_in = 0.8e-3
    fn, ln, fn_sd, l_sd = [], [], [], []
    for seed in range(200):
        theta, tip, cl, fn_true, _ = observed(l_in, KINK, np.random.default_rng(1000 + seed))
        res = fit(theta, tip, cl, prior=hole_prior if with_prior else None)
        assert res.converged
        fn.append(res.estimate.normal_force)
        ln.append(res.inserted_length)
        fn_sd.append(res.normal_force_std_total)
        l_sd.append(res.inserted_length_std)
    ratio_f = np.std(fn) / np.median(fn_sd)
    ratio_l = np.std(ln) / np.median(l_sd)
    print(f"\nprior {with_prior}: empirical / stated std: normal force {ratio_f:.2f}, l_in {ratio_l:.2f}; "
          f"bias {np.mean(fn) / fn_true - 1:+.4f}, {np.mean(ln) - l_in:+.2e} m")
    assert 0.7 <= ratio_f <= 1.3 and 0.7 <= ratio_l <= 1.3
    assert abs(np.mean(fn) - fn_true) <= 3.0 * np.std(fn) / math.sqrt(len(fn))    # unbiased to the MC's precision


def test_a_warm_start_from_the_previous_frame_finds_the_same_and_a_wrong_hint_is_recovered():
    """A wire fed on 0.3 -> 0.8 mm in 6 frames, each fit warm-started from the previous frame's result with the
    feed as the hint (as the force node tracks it): the cold fit's answer, in fewer evaluations; a hint 0.5 mm off
    (the start of a wrong basin) still ends at the cold fit's answer."""
    prev, prev_l = None, None
    for k, l_in in enumerate(np.linspace(0.3e-3, 0.8e-3, 6)):
        theta, tip, cl, _, _ = observed(l_in, KINK, np.random.default_rng(40 + k))
        cold = fit(theta, tip, cl, prior=hole_prior)
        hint = None if prev is None else prev.inserted_length + (l_in - prev_l)
        warm = fit(theta, tip, cl, prior=hole_prior, initial=prev, inserted_hint=hint)
        assert warm.converged and warm.estimate.valid
        assert warm.inserted_length == pytest.approx(cold.inserted_length, abs=0.5 * cold.inserted_length_std)
        assert warm.estimate.normal_force == pytest.approx(cold.estimate.normal_force,
                                                           abs=0.5 * cold.normal_force_std_total)
        if prev is not None:
            assert warm.iterations < cold.iterations
        prev, prev_l = warm, l_in
    off = fit(theta, tip, cl, prior=hole_prior, inserted_hint=1.3e-3)
    assert off.inserted_length == pytest.approx(cold.inserted_length, abs=0.5 * cold.inserted_length_std)


def test_a_wire_loaded_at_its_tip_gives_no_inserted_part():
    theta, tip, cl, fn_true, _ = observed(0.0, 0.0, np.random.default_rng(7))
    res = fit(theta, tip, cl, prior=hole_prior)
    assert res.estimate.valid and res.inserted_length <= 0.1e-3
    assert res.estimate.normal_force == pytest.approx(fn_true, abs=3.0 * res.normal_force_std_total)


def test_a_wire_bent_the_other_way_gives_the_mirrored_answer():
    theta, tip, cl, _, _ = observed(0.5e-3, KINK, np.random.default_rng(3))
    up = fit(theta, tip, cl, prior=hole_prior)
    down = fit(-theta, tip * [1.0, -1.0], cl * [1.0, -1.0], prior=hole_prior)
    assert down.inserted_length == pytest.approx(up.inserted_length, rel=1e-9)
    np.testing.assert_allclose(down.estimate.force, up.estimate.force * [1.0, -1.0], rtol=1e-9)
    assert (down.estimate.n, down.estimate.P, down.estimate.tip_angle, down.straight_angle) == pytest.approx(
        (-up.estimate.n, -up.estimate.P, -up.estimate.tip_angle, -up.straight_angle), rel=1e-9)
    assert down.normal_force_std_total == pytest.approx(up.normal_force_std_total, rel=1e-9)
    flip = np.array([-1.0, -1.0, 1.0, -1.0])
    np.testing.assert_allclose(down.parameter_covariance, up.parameter_covariance * np.outer(flip, flip),
                               rtol=1e-7, atol=1e-30)


def test_a_callable_prior_gets_the_angle_at_the_hole():
    theta, tip, cl, _, _ = observed(0.5e-3, KINK, np.random.default_rng(3))
    seen = []

    def prior(th_h):
        seen.append(th_h)
        return hole_prior(th_h)

    res = fit(theta, tip, cl, prior=prior)
    # the cantilever's end angle at H (REL_H), not the straight part's (8 deg off)
    assert res.prior_active and seen[-1] == pytest.approx(REL_H, abs=math.radians(1.0))
    assert res.estimate.tip_angle == pytest.approx(seen[-1], abs=1e-3)


def test_the_result_is_a_hole_result():
    theta, tip, cl, _, _ = observed(0.5e-3, KINK, np.random.default_rng(5))
    res = fit(theta, tip, cl, prior=hole_prior)
    assert isinstance(res, sensing.HoleResult)
    assert res.loaded_length + res.inserted_length == pytest.approx(LENGTH)
    assert res.parameter_covariance.shape == (4, 4) and res.force_covariance.shape == (2, 2)
    assert res.inserted_length_std == pytest.approx(math.sqrt(res.parameter_covariance[2, 2]))
    assert np.all(np.linalg.eigvalsh(res.force_covariance - res.estimate.covariance) >= -1e-12 * np.trace(
        res.force_covariance))      # l_in's uncertainty only adds
    assert res.points_inserted >= 20 and res.iterations >= 1


def test_bad_inputs_raise():
    theta, tip, cl, _, _ = observed(0.5e-3, KINK, np.random.default_rng(1))
    bad = [
        (dict(tip=None), "needs the tip and the centerline"),
        (dict(centerline=None), "needs the tip and the centerline"),
        (dict(centerline=cl[:3]), r"N >= 4"),
        (dict(centerline=cl.T), r"N >= 4"),
        (dict(tip=tip[:1]), r"shape \(2,\)"),
        (dict(centerline=np.vstack([cl, [math.nan, 0.0]])), "non-finite"),
        (dict(tip=np.array([math.inf, 0.0])), "non-finite"),
        (dict(tip_angle=math.nan), "non-finite"),
        (dict(tip_angle=4.0), "outside"),
        (dict(tip_angle="up"), "must be numbers"),
        (dict(length=0.0), "length"),
        (dict(EI=-1.0), "EI"),
        (dict(min_loaded_fraction=0.0), "min_loaded_fraction"),
        (dict(inserted_hint=math.nan), "inserted_hint"),
        (dict(inserted_hint=-1e-3), "inserted_hint"),
        (dict(initial=(0.2, 0.3)), "initial"),
        (dict(prior="hole"), "prior"),
        (dict(prior=("contact", [0.0, 0.0], 0.1)), "surface_normal"),
        (dict(prior=lambda th: 5), "prior"),
        (dict(noise_std={"centerline": -1.0}), "noise_std"),
        (dict(max_iter=0), "max_iter"),
        (dict(flavour=1), "unknown option"),
    ]
    for change, match in bad:
        args = dict(length=LENGTH, EI=EI, tip_angle=theta, tip=tip, centerline=cl)
        args.update(change)
        with pytest.raises(ValueError, match=match):
            hole_fit.estimate_force_in_vessel(**args)


def test_degenerate_observations_give_an_invalid_estimate_not_a_crash():
    xs = np.linspace(0.0, LENGTH, 100)
    straight = np.column_stack([xs, np.zeros(100)])
    res = fit(0.0, straight[-1], straight[:-1], prior=hole_prior)
    assert not res.estimate.valid and res.estimate.no_contact      # a straight wire: no load
    res = fit(0.0, np.zeros(2), np.zeros((10, 2)))
    assert not res.estimate.valid
    rng = np.random.default_rng(0)
    res = fit(1.0, rng.normal(0.0, 1e-3, 2), rng.normal(0.0, 1e-3, (50, 2)), prior=hole_prior)
    assert not res.estimate.valid


def test_a_measured_inserted_length_enters_as_one_more_residual():
    """inserted_prior = (mean, std): a Gaussian measurement of l_in (vision's kinked fit).  On a noise-free wire the
    fit's l_in is then the precision-weighted mean of the shape's answer (the truth, its std sigma_s from the fit
    without the prior) and the measurement's, l = (l_true / sigma_s^2 + m / s^2) / (1 / sigma_s^2 + 1 / s^2), to
    first order; the term is kept out of chi2 (the data's: what pulling l_in off costs the shape) and the stated
    std shrinks to the combined one."""
    l_in = 0.8e-3
    theta, tip, cl, _, _ = observed(l_in, KINK, None, noise=False)
    free = fit(theta, tip, cl, prior=hole_prior, chi_tol=1e-14)
    sigma_s = free.inserted_length_std
    for m, s in ((l_in + 3 * sigma_s, sigma_s), (l_in - 2 * sigma_s, 0.5 * sigma_s)):
        res = fit(theta, tip, cl, prior=hole_prior, chi_tol=1e-14, inserted_prior=(m, s))
        want = (l_in / sigma_s ** 2 + m / s ** 2) / (1 / sigma_s ** 2 + 1 / s ** 2)
        assert res.converged
        assert res.inserted_length == pytest.approx(want, abs=0.15 * abs(want - l_in))
        assert res.inserted_length_std == pytest.approx((1 / sigma_s ** 2 + 1 / s ** 2) ** -0.5, rel=0.15)
        # the data's chi2 is what pulling l_in off the shape's answer costs it: (l - l_true)^2 / sigma_s^2
        assert res.chi2 == pytest.approx((res.inserted_length - l_in) ** 2 / sigma_s ** 2, rel=0.3)
    for bad in ((math.nan, 1e-5), (1e-3, 0.0), (1e-3,), "x"):
        with pytest.raises(ValueError, match="inserted_prior"):
            fit(theta, tip, cl, inserted_prior=bad)
