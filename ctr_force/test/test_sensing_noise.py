"""Acceptance 2 of ctr_force.sensing: Monte Carlo with noisy observations over the seed's range.

Seed 000 Sec. 5: 5 mm of 70 um NiTi (E = 57.85 GPa), relative tip angle 5-30 deg, load direction
n in [tan 30 deg, tan 60 deg].  Truth from the independent solve_ivp elastica of test_sensing.py;
observations: 200 centreline points at random (unknown) arc lengths with 5 um Gaussian noise on
each coordinate, the tip angle with 0.2 deg noise; the seed's scan gets the tip (the noisy last
point) and the same tip angle.

The information limit: the Cramer-Rao bound on the force component normal to the wire at its tip,
from the Fisher information of exactly this noise model, with sensitivities by central differences
of ctr_kinematics.beam's exact shapes with respect to the load (P, n) (independent of the
estimator's analytic derivatives).  Each point's arc length is a nuisance parameter, so a point
informs only through its normal component (Schur complement: nu . dr/dq / std).  Over the 300
cases the bound alone implies a p95 of 3.4 % for the shape-only estimate (1.96 sigma_CRB: 5.5 %
median at 5-8 deg, 3.5 % at 8-12 deg, 2.2 % at 12-20 deg, 1.4 % at 20-30 deg): the 3 % goal is
below the information limit at small tip angles, where the load is small and the same absolute
error is a larger fraction of it.  The test therefore asks for an efficient estimate (p95 within
15 % of the bound's, errors matching the bound in the mean square) and for 3 % under the seed's
direction prior, which adds the information the shape lacks.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.special import ndtr

from ctr_force import sensing
from ctr_kinematics import beam

_spec = importlib.util.spec_from_file_location(
    "ctr_force_test_sensing_harness", pathlib.Path(__file__).with_name("test_sensing.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

POINT_STD = 5e-6                 # [m]
ANGLE_STD = math.radians(0.2)    # [rad]
N_MIN, N_MAX = math.tan(math.pi / 6), math.tan(math.pi / 3)
NOISE = {"centerline": POINT_STD, "tip_angle": ANGLE_STD, "tip": POINT_STD}
N_TRUTHS, DRAWS = 75, 4          # 300 trials
CONTACT_NORMAL = np.array([math.cos(math.radians(135)), math.sin(math.radians(135))])
CONTACT_MU = 0.3


def _normal_component(force, tip_angle):
    return float(force @ np.array([-math.sin(tip_angle), math.cos(tip_angle)]))


@pytest.fixture(scope="module")
def trials():
    """Truths and noisy observations (seeded), with our estimates under both priors."""
    rng = np.random.default_rng(20120401)
    half = math.atan(CONTACT_MU)
    out = []
    for k in range(N_TRUTHS):
        theta = math.radians(rng.uniform(5.0, 30.0))
        if k % 2 == 0:   # direction drawn from the n-interval prior
            n = rng.uniform(N_MIN, N_MAX)
            prior = ("n_interval", N_MIN, N_MAX)
        else:            # direction drawn from the friction-cone prior (uniform in angle)
            phi = math.radians(135) + rng.uniform(-half, half)
            n = -1.0 / math.tan(phi)
            prior = ("contact", CONTACT_NORMAL, CONTACT_MU)
        truth = harness.Elastica(harness.WIRE_LENGTH, harness.WIRE_EI, theta, n, rtol=1e-10)
        for _ in range(DRAWS):
            obs_angle, pts, tip, s = harness.make_observation(truth, rng, 200, POINT_STD, ANGLE_STD,
                                                              return_s=True)
            est = sensing.estimate_force(harness.WIRE_LENGTH, harness.WIRE_EI, obs_angle, centerline=pts,
                                         noise_std=NOISE, prior=prior)
            out.append({"truth": truth, "angle": obs_angle, "tip": tip, "est": est, "prior": prior[0],
                        "crb": _crb_normal_std(theta, n, s)})
    return out


def _crb_normal_std(theta, n, s):
    """Cramer-Rao bound [N] on the tip-normal force component for points at arc lengths s [m].

    Fisher information of (P, n) for: the tip angle with std ANGLE_STD, and each centreline point
    with isotropic std POINT_STD at an unknown arc length (eliminating it leaves its normal
    component, nu . dr/dq at fixed s).  Sensitivities by central differences of the exact shape of
    ctr_kinematics.beam.cantilever_from_load (relative step 1e-6 in P, 1e-6 in n); F_normal =
    P (n sin theta_L + cos theta_L) with theta_L(P, n) from the same differences.
    """
    length, ei = harness.WIRE_LENGTH, harness.WIRE_EI
    big_p = beam.solve_cantilever(length, ei, theta, n).P
    th, _, _ = beam.cantilever_from_load(length, ei, big_p, n).shape(s)
    normal = np.column_stack([-np.sin(th), np.cos(th)])
    steps = (big_p * 1e-6, 1e-6)
    d_theta, d_normal = np.empty(2), np.empty((len(s), 2))
    for j, h in enumerate(steps):
        side = []
        for sign in (1.0, -1.0):
            dq = np.array([big_p, n]) + sign * h * np.eye(2)[j]
            cant = beam.cantilever_from_load(length, ei, dq[0], dq[1])
            _, x, y = cant.shape(s)
            side.append((cant.tip_angle, np.column_stack([x, y])))
        d_theta[j] = (side[0][0] - side[1][0]) / (2 * h)
        d_normal[:, j] = np.einsum("ik,ik->i", normal, side[0][1] - side[1][1]) / (2 * h)
    fisher = np.outer(d_theta, d_theta) / ANGLE_STD ** 2 + d_normal.T @ d_normal / POINT_STD ** 2
    sn, cs = math.sin(theta), math.cos(theta)
    grad = np.array([n * sn + cs, big_p * sn]) + big_p * (n * cs - sn) * d_theta
    return float(math.sqrt(grad @ np.linalg.solve(fisher, grad)))


def _p95_of_gaussian_errors(rel_std):
    """p95 of |error| over trials whose errors are N(0, rel_std_i^2): solves mean P(|e_i| > x) = 5 %."""
    rel_std = np.asarray(rel_std)
    return brentq(lambda x: float(np.mean(2.0 * ndtr(-x / rel_std))) - 0.05, 1e-9, 1.0)


def test_normal_component_at_the_information_limit_and_covariance_consistent(trials):
    rel, rel_prior, nees, z2, z2_crb, std_ratio, rel_crb, valid = [], [], [], [], [], [], [], []
    for t in trials:
        truth, est = t["truth"], t["est"]
        valid.append(est.valid)
        fn_true = _normal_component(truth.force, truth.tip_angle)
        rel.append(abs(est.normal_force - fn_true) / fn_true)
        rel_prior.append(abs(est.prior_magnitude.normal_mean - fn_true) / fn_true)
        z2.append(((est.normal_force - fn_true) / est.normal_force_std) ** 2)
        z2_crb.append(((est.normal_force - fn_true) / t["crb"]) ** 2)
        std_ratio.append(est.normal_force_std / t["crb"])
        rel_crb.append(t["crb"] / fn_true)
        err = est.force - truth.force
        nees.append(float(err @ np.linalg.solve(est.covariance, err)) / 2.0)
    p95, p95_prior = float(np.percentile(rel, 95)), float(np.percentile(rel_prior, 95))
    p95_crb = _p95_of_gaussian_errors(rel_crb)
    mean_nees = float(np.mean(nees))
    angles = np.degrees([t["truth"].tip_angle for t in trials])
    bands = "; ".join(
        f"{lo}-{hi} deg {196 * np.median(np.array(rel_crb)[(angles >= lo) & (angles < hi)]):.2f} %"
        for lo, hi in ((5, 8), (8, 12), (12, 20), (20, 31)))
    print(f"\nnormal force error p95: shape alone {100 * p95:.2f} % (Cramer-Rao bound implies "
          f"{100 * p95_crb:.2f} %; 1.96 sigma_CRB median {196 * np.median(rel_crb):.2f} %, by tip angle: "
          f"{bands}), under the direction prior {100 * p95_prior:.2f} % (goal 3 %); "
          f"mean (err / sigma_CRB)^2 {np.mean(z2_crb):.3f}, stated std / sigma_CRB "
          f"{np.min(std_ratio):.3f}-{np.max(std_ratio):.3f}; NEES/dof {mean_nees:.3f} (goal 0.5-2); "
          f"normal z^2 {np.mean(z2):.3f}; valid {np.mean(valid):.3f}")
    assert np.mean(valid) > 0.95
    # With the seed's own assumption on the direction (its n interval, or the friction cone), the
    # normal component is within 3 % (p95).
    assert p95_prior < 0.03
    # From the shape alone, 3 % where the information allows it, otherwise the estimate is
    # efficient: its p95 within 15 % of the bound's (the p95 of 300 draws scatters by ~5 %), its
    # errors the bound's in the mean square (sampling std of the mean of 300 chi^2_1: 0.08), and its
    # stated std the bound itself.
    assert p95 <= max(0.03, 1.15 * p95_crb)
    assert 0.8 < float(np.mean(z2_crb)) < 1.25
    assert 0.95 < float(np.min(std_ratio)) and float(np.max(std_ratio)) < 1.05
    # the reported covariance is consistent with the actual errors
    assert 0.5 < mean_nees < 2.0
    assert 0.5 < float(np.mean(z2)) < 2.0


def test_the_axial_component_is_reported_as_unobservable(trials):
    # the covariance is very elongated: its large axis is about along the wire, and its std is much
    # larger than that of the normal component
    ratios, angles = [], []
    for t in trials:
        w, vecs = np.linalg.eigh(t["est"].covariance)
        ratios.append(math.sqrt(w[1] / w[0]))
        big = vecs[:, 1]
        th = t["est"].tip_angle
        angles.append(abs(big @ np.array([math.cos(th), math.sin(th)])))
    print(f"\ncovariance axis ratio median {np.median(ratios):.1f}; |cos| of big axis vs tip tangent "
          f"median {np.median(angles):.3f}")
    assert np.median(ratios) > 10.0
    assert np.median(angles) > 0.8


@pytest.mark.parametrize("kind", ["n_interval", "contact"])
def test_magnitude_under_direction_prior_covers_the_truth(trials, kind):
    sel = [t for t in trials if t["prior"] == kind]
    inside = [t["est"].prior_magnitude.interval95[0] <= t["truth"].magnitude <= t["est"].prior_magnitude.interval95[1]
              for t in sel]
    rel = [abs(t["est"].prior_magnitude.median - t["truth"].magnitude) / t["truth"].magnitude for t in sel]
    rel_std = [t["est"].prior_magnitude.std / t["est"].prior_magnitude.mean for t in sel]
    inside_normal = [
        t["est"].prior_magnitude.normal_interval95[0] <= _normal_component(t["truth"].force, t["truth"].tip_angle)
        <= t["est"].prior_magnitude.normal_interval95[1] for t in sel]
    rate = float(np.mean(inside))
    rate_normal = float(np.mean(inside_normal))
    print(f"\n|F| under the {kind} prior: 95 % interval covers the truth in {100 * rate:.1f} % of "
          f"{len(sel)} trials; median error {100 * np.median(rel):.2f} %, median stated std "
          f"{100 * np.median(rel_std):.2f} %; F_normal interval covers in {100 * rate_normal:.1f} %")
    assert 0.88 <= rate <= 0.995
    assert 0.88 <= rate_normal <= 0.995


def test_seed_scan_on_the_same_data_is_worse_on_the_normal_component(trials):
    interpolation = pytest.importorskip("ctr_kinematics.interpolation")
    # the seed's grid (Sec. 5: deflection interval [0, 30 deg]), widened to 32 deg so that the noisy
    # observed tip angles of the 30 deg truths stay inside it
    model = interpolation.InterpolatedCantilever((0.0, math.radians(32)), (N_MIN, N_MAX))
    ours, ours_prior, seed, ours_mag, seed_mag = [], [], [], [], []
    for t in trials[::2]:
        truth, est = t["truth"], t["est"]
        scan = sensing.seed_scan_estimate(harness.WIRE_LENGTH, harness.WIRE_EI, t["angle"], t["tip"],
                                          (N_MIN, N_MAX), model=model)
        fn_true = _normal_component(truth.force, truth.tip_angle)
        ours.append(abs(est.normal_force - fn_true) / fn_true)
        ours_prior.append(abs(est.prior_magnitude.normal_mean - fn_true) / fn_true)
        seed.append(abs(scan.normal_force - fn_true) / fn_true)
        ours_mag.append(abs(est.prior_magnitude.median - truth.magnitude) / truth.magnitude)
        seed_mag.append(abs(scan.magnitude - truth.magnitude) / truth.magnitude)
    p_ours, p_seed = np.percentile(ours, 95), np.percentile(seed, 95)
    print(f"\nnormal force error p95: ours {100 * p_ours:.2f} % (under the prior "
          f"{100 * np.percentile(ours_prior, 95):.2f} %), seed scan {100 * p_seed:.2f} %; "
          f"|F| error p95: ours (prior median) {100 * np.percentile(ours_mag, 95):.2f} %, "
          f"seed scan {100 * np.percentile(seed_mag, 95):.2f} %")
    assert p_ours < p_seed
