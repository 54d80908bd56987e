"""Tests of the ctr-design command line (ctr_kinematics.design_cli): main() with argv lists, numbers checked
against independent formulas (elastica solved with scipy.integrate.solve_bvp, I = pi (OD^4 - ID^4)/64,
c = (1 + nu) k1 k2) and seed 000's worked example 2 (|F| = 2.485 mN, P = 1.379 mN)."""

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from ctr_kinematics.design_cli import main

WIRE = ["--length", "5e-3", "--diameter", "70e-6", "--youngs-modulus", "57.85e9"]
EI_WIRE = 57.85e9 * math.pi * (70e-6) ** 4 / 64


def _run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _elastica(L, EI, P, n):
    """EI theta'' = -P (cos theta + n sin theta), theta(0) = 0, theta'(L) = 0; x' = cos, y' = sin.

    Solved in sigma = s/L with solve_bvp; returns (theta(L), theta'(L), x(L), y(L)) in SI units.
    """
    q = P * L * L / EI

    def f(t, y):
        return np.vstack([y[1], -q * (np.cos(y[0]) + n * np.sin(y[0])), np.cos(y[0]), np.sin(y[0])])

    def bc(ya, yb):
        return np.array([ya[0], yb[1], ya[2], ya[3]])

    t = np.linspace(0, 1, 30)
    sol = solve_bvp(f, bc, t, np.vstack([0.3 * t, 0.3 * np.ones_like(t), t, 0.1 * t]), tol=1e-9, max_nodes=20000)
    assert sol.success
    th, dth, x, y = sol.sol(1.0)
    return th, dth / L, x * L, y * L


def test_beam_tip_angle_to_load_matches_seed_example_and_elastica(capsys):
    code, out, _ = _run(["beam", *WIRE, "--tip-angle", "0.35", "--n", "1.5", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert d["EI_Nm2"] == pytest.approx(EI_WIRE, rel=1e-12)
    assert d["force_magnitude_N"] == pytest.approx(d["P_N"] * math.sqrt(1 + 1.5 ** 2), rel=1e-12)
    th, dth, x, y = _elastica(5e-3, EI_WIRE, d["P_N"], 1.5)
    assert th == pytest.approx(0.35, abs=1e-8)
    np.testing.assert_allclose(d["tip_m"], [x, y], atol=1e-10)


def test_beam_reproduces_seed000_example2(capsys):
    # seed 000 Sec. 5 / Table 2: 5 mm wire, E = 57.85 GPa, I = 1.18e-18 m^4, 20 deg, n = 1.5:
    # |F| = 2.485 mN, P = 1.379 mN (docs/seeds.md), tip observed at (4.84, 1.14) mm
    d_equiv = (64 * 1.18e-18 / math.pi) ** 0.25
    argv = ["beam", "--length", "5e-3", "--diameter", repr(d_equiv), "--youngs-modulus", "57.85e9",
            "--tip-angle", repr(math.radians(20)), "--n", "1.5", "--json"]
    code, out, _ = _run(argv, capsys)
    assert code == 0
    d = json.loads(out)
    assert d["force_magnitude_N"] == pytest.approx(2.485e-3, abs=0.5e-6)
    assert d["P_N"] == pytest.approx(1.379e-3, abs=0.5e-6)
    np.testing.assert_allclose(d["tip_m"], [4.84e-3, 1.14e-3], atol=0.005e-3)


def test_beam_load_to_tip_angle_matches_elastica(capsys):
    code, out, _ = _run(["beam", *WIRE, "--force", "1e-3", "--n", "0.5", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    th, _, x, y = _elastica(5e-3, EI_WIRE, 1e-3, 0.5)
    assert d["tip_angle_rad"] == pytest.approx(th, abs=1e-8)
    np.testing.assert_allclose(d["tip_m"], [x, y], atol=1e-10)
    # --force-magnitude is |F| = P sqrt(1 + n^2)
    code, out2, _ = _run(["beam", *WIRE, "--force-magnitude", str(1e-3 * math.sqrt(1.25)), "--n", "0.5", "--json"],
                         capsys)
    assert code == 0
    assert json.loads(out2)["tip_angle_rad"] == pytest.approx(th, abs=1e-8)


def test_beam_human_output_has_units(capsys):
    code, out, _ = _run(["beam", *WIRE, "--tip-angle", "0.35", "--n", "1.5"], capsys)
    assert code == 0
    assert "P_N" in out and "tip_m" in out and "force_magnitude_N" in out


def test_pair_seed000_angle_tube_over_inner_tube(capsys):
    argv = ["pair", "--outer-od", "0.55e-3", "--outer-id", "0.25e-3", "--inner-od", "0.2e-3", "--inner-id",
            "0.1e-3", "--youngs-modulus", "57.85e9", "--curvature", "104.72", "--inner-curvature", "0",
            "--length", "5e-3", "--json"]
    code, out, _ = _run(argv, capsys)
    assert code == 0
    d = json.loads(out)
    assert d["stiffness_ratio"] == pytest.approx((0.55 ** 4 - 0.25 ** 4) / (0.2 ** 4 - 0.1 ** 4), rel=1e-12)
    assert int(d["stiffness_ratio"]) == 58          # seed 000 Sec. 2.2
    assert d["dominating"] is True
    assert d["dominance_threshold_ratio"] == pytest.approx(1 / 0.05 - 1)
    assert d["c_per_m2"] == 0.0 and d["snap_through_possible"] is False


def test_pair_balanced_curved_pair_snaps(capsys):
    k, L, nu = 20.0, 0.1, 0.3
    argv = ["pair", "--outer-od", "1.455e-3", "--outer-id", "1.346e-3", "--inner-od", "1.257e-3", "--inner-id",
            "1.067e-3", "--youngs-modulus", "50e9", "--curvature", str(k), "--length", str(L), "--json"]
    code, out, _ = _run(argv, capsys)
    assert code == 0
    d = json.loads(out)
    c = (1 + nu) * k * k
    assert d["c_per_m2"] == pytest.approx(c, rel=1e-12)
    assert d["L_sqrt_c"] == pytest.approx(L * math.sqrt(c), rel=1e-12)
    assert d["snap_through_possible"] is (L * math.sqrt(c) > math.pi / 2)
    assert d["critical_length_m"] == pytest.approx(math.pi / 2 / math.sqrt(c), rel=1e-12)
    assert d["dominating"] is False                  # seed 001 Sec. V pair: ratio ~ 1 (0.8 to 1.2)
    assert 0.8 < d["stiffness_ratio"] < 1.2
    assert len(d["tip_twists_at_alpha0_pi_rad"]) == 3


@pytest.mark.parametrize("argv,needle", [
    (["beam", *WIRE, "--tip-angle", "2.0", "--n", "0.0"], "pi/2"),
    (["beam", "--length", "0", "--diameter", "70e-6", "--youngs-modulus", "57.85e9", "--tip-angle", "0.3",
      "--n", "0"], "length"),
    (["beam", *WIRE[:4], "--youngs-modulus", "nan", "--tip-angle", "0.3", "--n", "0"], "youngs-modulus"),
    (["pair", "--outer-od", "0.2e-3", "--outer-id", "0.3e-3", "--inner-od", "0.1e-3", "--youngs-modulus", "5e10",
      "--curvature", "10", "--length", "0.01"], "inner diameter"),
    (["pair", "--outer-od", "0.5e-3", "--outer-id", "0.3e-3", "--inner-od", "0.1e-3", "--youngs-modulus", "5e10",
      "--curvature", "10", "--length", "0.01", "--nu", "0.9"], "nu"),
])
def test_bad_input_gives_clear_error(argv, needle, capsys):
    code, out, err = _run(argv, capsys)
    assert code == 2
    assert out == ""
    assert needle in err


def test_usage_errors_and_help(capsys):
    code, _, err = _run(["beam", *WIRE, "--n", "1"], capsys)           # no load or angle given
    assert code == 2 and "one of the arguments" in err
    code, _, err = _run(["beam", *WIRE, "--n", "1", "--tip-angle", "0.1", "--force", "1e-3"], capsys)
    assert code == 2 and "not allowed with" in err
    code, out, _ = _run(["pair", "--help"], capsys)
    assert code == 0 and "[m]" in out and "[Pa]" in out and "[1/m]" in out
