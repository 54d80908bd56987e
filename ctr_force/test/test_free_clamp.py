"""ctr_force.sensing.estimate_force_free_clamp: the clamp tangent (vision's exit angle) as an uncertain
observation.  Truth from ctr_kinematics.beam's closed-form cantilever (independent of the fitted model)."""
import math

import numpy as np
import pytest

from ctr_force import sensing
from ctr_kinematics.beam import solve_cantilever

LENGTH = 1.5e-3                              # [m] the demo's wire in the vessel
EI = 57.85e9 * math.pi * (0.07e-3) ** 4 / 64
NOISE = sensing.NoiseStd(centerline=5e-6, tip_angle=math.radians(0.5), tip=10e-6)
REL, N = 0.2, 0.5                            # relative tip angle [rad], load direction


def observed(delta_true, rng):
    """The exact cantilever seen from a clamp frame whose x axis is turned by -delta_true from the true tangent
    (the exit angle read delta_true too low): points R(delta) p, tip angle theta + delta; with noise."""
    cant = solve_cantilever(LENGTH, EI, REL, N)
    s = np.sort(rng.uniform(0.0, LENGTH, 60))
    s[-1] = LENGTH
    _, x, y = cant.shape(s)
    c, sn = math.cos(delta_true), math.sin(delta_true)
    pts = np.column_stack([x, y]) @ np.array([[c, -sn], [sn, c]]).T
    pts = pts + rng.normal(0.0, NOISE.centerline, pts.shape)
    theta = REL + delta_true + rng.normal(0.0, NOISE.tip_angle)
    f_normal = float(cant.force @ [-math.sin(REL), math.cos(REL)])
    return theta, pts[-1].copy(), pts[:-1], f_normal


def test_a_wrong_exit_angle_is_found_and_the_shape_explained():
    # 20 noisy observations of the same wire, each with the exit angle read 1.5 deg wrong (demo: up to 1.9 deg)
    delta, runs = math.radians(1.5), 20
    fixed_wrong = valid = covered = 0
    for seed in range(runs):
        theta, tip, cl, fn_true = observed(delta, np.random.default_rng(100 + seed))
        plain = sensing.estimate_force(LENGTH, EI, theta, tip=tip, centerline=cl, noise_std=NOISE)
        res = sensing.estimate_force_free_clamp(LENGTH, EI, theta, tip=tip, centerline=cl, noise_std=NOISE,
                                                exit_angle_std=math.radians(1.0))
        e = res.estimate
        sd = math.sqrt(e.normal_force_std ** 2 + res.normal_force_var_delta)
        fixed_wrong += (not plain.valid) or abs(plain.normal_force - fn_true) > 3.0 * plain.normal_force_std
        valid += e.valid
        covered += bool(e.valid and abs(e.normal_force - fn_true) <= 3.0 * sd
                        and abs(res.delta - delta) <= 3.0 * res.delta_std)
        if seed == 0:
            print(f"\nclamp read {math.degrees(delta):.2f} deg wrong: fixed clamp: valid {plain.valid}, chi2 "
                  f"{plain.chi2:.1f}/{plain.dof}, F_normal {plain.normal_force * 1e3:.3f} +- "
                  f"{plain.normal_force_std * 1e3:.3f} mN; free clamp: delta {math.degrees(res.delta):.3f} +- "
                  f"{math.degrees(res.delta_std):.3f} deg, chi2 {e.chi2:.1f}, F_normal {e.normal_force * 1e3:.3f} +- "
                  f"{sd * 1e3:.3f} mN; truth {fn_true * 1e3:.3f} mN")
    print(f"{runs} runs: the fixed clamp failed or missed the truth by > 3 of its std in {fixed_wrong}; the free "
          f"clamp was valid in {valid} and within 3 std of the truth (delta and F_normal) in {covered}")
    # measured (seeds 100-129): fixed clamp wrong 26/30; free clamp valid 28/30, covering 27/30 (a 3-sigma
    # coverage of 90 %: the delta method's linearisation understates the spread somewhat)
    assert fixed_wrong >= 0.7 * runs
    assert valid >= 0.85 * runs and covered >= 0.8 * runs


def test_a_right_exit_angle_is_left_alone():
    rng = np.random.default_rng(4)
    theta, tip, cl, fn_true = observed(0.0, rng)
    plain = sensing.estimate_force(LENGTH, EI, theta, tip=tip, centerline=cl, noise_std=NOISE)
    res = sensing.estimate_force_free_clamp(LENGTH, EI, theta, tip=tip, centerline=cl, noise_std=NOISE,
                                            exit_angle_std=math.radians(1.0))
    assert plain.valid and res.estimate.valid
    assert res.delta_std < math.radians(1.0)          # the shape pins the clamp better than its prior
    assert abs(res.delta) <= 3.0 * res.delta_std
    assert res.estimate.chi2 <= plain.chi2 + 1e-9                      # never a worse fit
    assert res.estimate.normal_force == pytest.approx(plain.normal_force, rel=0.05)


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match="exit_angle_std"):
        sensing.estimate_force_free_clamp(LENGTH, EI, 0.1, tip=np.array([LENGTH, 1e-4]), exit_angle_std=0.0)


def test_a_callable_prior_is_built_for_the_turned_frame():
    # the hole's prior (cone about the wire's normal at its tip) depends on the relative tip angle, which the
    # turn changes: given as prior(delta), it is asked for the turned frame's angle
    theta, tip, cl, fn_true = observed(math.radians(1.5), np.random.default_rng(7))
    asked = []

    def hole(d):
        asked.append(d)
        th = theta - d
        return ("contact", math.copysign(1.0, th) * np.array([-math.sin(th), math.cos(th)]), 0.1)

    res = sensing.estimate_force_free_clamp(LENGTH, EI, theta, tip=tip, centerline=cl, noise_std=NOISE,
                                            prior=hole, prior_nodes=9)
    assert asked == [res.delta] and res.estimate.prior_magnitude is not None
    # the load (n = 0.5) is not transverse (n = tan 0.2 = 0.2): the prior is only roughly right here, so the
    # check is the normal force, which the shape fixes whatever the prior
    assert res.estimate.valid
    sd = math.sqrt(res.estimate.normal_force_std ** 2 + res.normal_force_var_delta)
    assert abs(res.estimate.normal_force - fn_true) <= 3.0 * sd
