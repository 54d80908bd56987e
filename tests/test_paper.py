"""`make paper` (bench/paper.py): its quick mode runs, writes every row of the table, and its numbers agree with
solutions computed here independently of the code they report on: seed 000's printed eqs. A2-A9 evaluated with
scipy's elliptic integrals and eq. A5 by quadrature (Table 2's theory), and boundary-value solves of the elastica
ODE EI theta'' = Fx sin theta - Fy cos theta (scipy.integrate.solve_bvp) for Example 1 and the Table 3 tube.

Conventions as in bench/paper.py: clamp frame (x along the clamp tangent, y to the bending side), tip load
F = P (-n, 1) (Howell's sign), SI units."""
from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_bvp
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "bench" / "paper.py"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """(summary, markdown text) of one `python bench/paper.py --quick` run into a scratch file."""
    out = tmp_path_factory.mktemp("paper") / "paper.md"
    r = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=280)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    return summary, out.read_text(encoding="utf-8")


def howell_printed(length, EI, tip_angle, n):
    """Seed 000 eqs. A2-A9 as printed (scipy's parameter m = t^2), alpha of eq. A5 by quadrature: (P [N], tip)."""
    eta = math.sqrt(1.0 + n * n)                                    # A3
    lam = math.sin(tip_angle) - n * math.cos(tip_angle)             # A4
    # A5, its 1/sqrt singularity at the tip removed by u = theta_L - w^2
    f = lambda w: 2.0 * w / math.sqrt(lam - math.sin(tip_angle - w * w) + n * math.cos(tip_angle - w * w))  # noqa
    alpha = quad(f, 0.0, math.sqrt(tip_angle), epsabs=1e-14, epsrel=1e-13)[0] / math.sqrt(2.0)
    gam = math.asin(math.sqrt((eta - n) / (eta + lam)))             # A6
    m = (eta + lam) / (2.0 * eta)                                   # A7, t^2
    core = ellipk(m) - ellipkinc(gam, m) + 2.0 * (ellipeinc(gam, m) - ellipe(m))
    root = math.sqrt(2.0 * eta * (eta + lam)) * math.cos(gam)
    scale = length / (alpha * eta ** 2.5)
    tip = np.array([(-n * eta * core + root) * scale, (eta * core + n * root) * scale])   # A2
    return alpha ** 2 * EI / length ** 2, tip                       # A9


def elastica_bvp(length, EI, force=None, tip_angle=None, n=None):
    """The cantilever clamped at the origin along +x by solve_bvp on (theta, theta', x, y), free tip (theta'(L) = 0):
    under a given tip force (Fx, Fy) [N], or at a given tip angle [rad] and direction n with P unknown.  Returns
    (P or Fy [N], tip angle [rad], tip (2,) [m])."""
    s = np.linspace(0.0, length, 60)
    guess = np.vstack([0.5 * s / length, np.full_like(s, 0.5 / length), s, 0.2 * s])
    if force is not None:
        fx, fy = force
        ode = lambda _s, z: np.vstack([z[1], (fx * np.sin(z[0]) - fy * np.cos(z[0])) / EI, np.cos(z[0]),  # noqa
                                       np.sin(z[0])])
        bc = lambda a, b: np.array([a[0], a[2], a[3], b[1]])  # noqa: E731
        sol = solve_bvp(ode, bc, s, guess, tol=1e-10, max_nodes=200000)
        P = fy
    else:
        ode = lambda _s, z, p: np.vstack([z[1], -p[0] * (np.cos(z[0]) + n * np.sin(z[0])) / EI,  # noqa: E731
                                          np.cos(z[0]), np.sin(z[0])])
        bc = lambda a, b, p: np.array([a[0], a[2], a[3], b[1], b[0] - tip_angle])  # noqa: E731
        sol = solve_bvp(ode, bc, s, guess, p=[EI / length ** 2], tol=1e-10, max_nodes=200000)
        P = float(sol.p[0])
    assert sol.status == 0, sol.message
    return P, float(sol.y[0, -1]), sol.y[2:, -1]


def test_table2_theory_matches_the_printed_elliptic_integrals(quick):
    summary, _ = quick
    th = summary["table2"]["theory"]
    P, tip = howell_printed(5e-3, 57.85e9 * 1.18e-18, math.radians(20.0), 1.5)
    assert th["P"] == pytest.approx(P, rel=1e-8)
    assert th["magnitude"] == pytest.approx(P * math.sqrt(1 + 1.5 ** 2), rel=1e-8)
    assert th["magnitude"] == pytest.approx(2.49e-3, abs=0.005e-3)          # seed Table 2, as printed
    assert np.allclose(th["tip"], tip, rtol=0, atol=1e-10)
    assert np.allclose(th["tip"], [4.84e-3, 1.14e-3], rtol=0, atol=0.005e-3)   # seed Sec. 5's observed tip


def test_table2_seed_scan_on_the_exact_tip_gives_the_seeds_result(quick):
    """Seed Table 2's sensed n_F 1.43 (55.1 deg), 2.44 mN come out of the scan on the exact tip; on the tip as
    printed (rounded to 0.01 mm) the scan's ill-conditioning moves n_F far off (docs/seeds.md)."""
    printed, exact, _, fit_exact, fit_cl = quick[0]["table2"]["estimates"]
    assert exact["n"] == pytest.approx(1.43, abs=0.01) and exact["magnitude"] == pytest.approx(2.44e-3, abs=0.01e-3)
    assert abs(printed["n"] - 1.43) > 0.2
    for est in (fit_exact, fit_cl):   # our fit on an exact observation of its own model
        assert est["n"] == pytest.approx(1.5, abs=1e-6) and abs(est["magnitude_error"]) < 1e-6


def test_example1_matches_an_independent_boundary_value_solve(quick):
    """Example 1 (100 mm, EI = 71.7 GPa x 7.85e-13 m^4, theta_L = 1 rad, n = 0): P = 17.375 N and the tip
    (73.836, 61.037) mm (docs/seeds.md), from solve_bvp with P unknown."""
    ex = quick[0]["example1"]
    P, th, tip = elastica_bvp(0.1, 71.7e9 * 7.85e-13, tip_angle=1.0, n=0.0)
    assert ex["ours"]["P"] == pytest.approx(P, rel=1e-6) and P == pytest.approx(17.375, abs=1e-3)
    assert np.allclose(ex["ours"]["tip"], tip, rtol=0, atol=1e-8)
    assert ex["ours"]["c3"] == pytest.approx(-0.1759, abs=1e-4) and ex["ours"]["c2"] == pytest.approx(1.2495, abs=1e-4)
    assert 0.004 < ex["ours"]["cubic_offset"] < 0.006      # seed: 0.5 % of L
    assert ex["ours"]["fig9_error"] < 0.012               # seed Fig. 9: < 1.2 %
    assert ex["worlds"]["elastica"]["tip_difference"] < 1e-9


def test_table3_loaded_shapes_match_an_independent_boundary_value_solve(quick):
    """The tube (OD 0.89, ID 0.76 mm, 100 mm, E 57.85 GPa) under 118 mN at each direction the quick run used: the
    tip angle and tip of each world's loaded shape against solve_bvp (the rod world, when present, to its
    discretisation: 1 mrad, 0.1 mm)."""
    t3 = quick[0]["table3"]
    EI = 57.85e9 * math.pi / 64 * ((0.89e-3) ** 4 - (0.76e-3) ** 4)
    for model, tol_th, tol_tip in (("elastica", 1e-7, 1e-8), ("rod", 1e-3, 1e-4)):
        w = t3["worlds"][model]
        if w is None:
            assert model == "rod"
            continue
        for d, th, tip in zip(w["directions_deg"], w["tip_angles"], w["tips"]):
            phi = math.radians(d)
            _, th_ref, tip_ref = elastica_bvp(0.1, EI, force=(-0.118 * math.sin(phi), 0.118 * math.cos(phi)))
            assert th == pytest.approx(th_ref, abs=tol_th), (model, d)
            assert np.allclose(tip, tip_ref, rtol=0, atol=tol_tip), (model, d)


def test_table3_statistics(quick):
    t3 = quick[0]["table3"]
    seed = t3["seed"]   # from seed Table 3's printed rows
    assert (round(seed["mag_max"], 1), round(seed["mag_rms"], 1)) == (3.3, 1.3)
    assert (round(seed["dir_max"], 1), round(seed["dir_rms"], 1)) == (7.6, 3.6)
    el = t3["worlds"]["elastica"]
    for method in ("tip", "centreline"):   # our fit on exact shapes of its own model
        assert el["clean"][method]["mag_max"] < 1e-6 and el["clean"][method]["dir_max"] < 1e-6
    for cond in ("noisy", "fine"):         # the whole centreline carries more than the tip pose
        assert el[cond]["centreline"]["dir_rms"] < el[cond]["tip"]["dir_rms"]
        assert el[cond]["centreline"]["count"] == 5 * 3


def test_the_markdown_has_every_row_and_both_world_columns(quick):
    summary, text = quick
    assert summary["quick"] is True
    rows = [ln for ln in text.splitlines() if ln.startswith("| ")]
    header, body = rows[0], rows[1:]
    assert "ours vs elastica world" in header and "ours vs independent world" in header
    for label in ("1 Example 1", "1 Fig. 7", "1 Fig. 9", "2 Table 1", "2 Sec. 5", "3 Table 2", "4 Table 3",
                  "5 Fig. 17", "6 Fig. 19 (a)", "6 Fig. 19 (k)", "6 Fig. 19 (l)"):
        assert any(r.startswith("| " + label) for r in body), label
    for r in body:
        cells = [c.strip() for c in r.replace("\\|", "").strip("|").split("|")]
        assert len(cells) == 5 and all(cells), r
        assert not any(c.startswith("n/a") for c in cells), r          # both worlds run
    fig17 = [r for r in body if r.startswith("| 5 Fig. 17")]
    assert len(fig17) == 3 and all("skipped (--quick)" in r for r in fig17)
    fig19 = [r for r in body if r.startswith("| 6 Fig. 19")]
    assert len(fig19) == 8 and all("skipped (--quick)" in r for r in fig19)


def _paper_module():
    spec = importlib.util.spec_from_file_location("paper_under_test", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_loaded_shape_of_each_world_and_an_unknown_model():
    paper = _paper_module()
    with pytest.raises(KeyError):
        paper.loaded_shape("no such model", 57.85e9, 1e-14, 0.1, (0.0, 0.1))
    cl, th = paper.loaded_shape("elastica", 57.85e9, 1.442e-14, 0.1, (0.0, 0.118))
    assert cl.shape == (paper.WORLD_POINTS, 2) and np.allclose(cl[0], 0.0) and 0.5 < th < 0.7
    cl, th = paper.loaded_shape("rod", 57.85e9, 1.442e-14, 0.1, (0.0, 0.118))
    tip_e = paper.loaded_shape("elastica", 57.85e9, 1.442e-14, 0.1, (0.0, 0.118))[0][-1]
    assert np.hypot(*(cl[-1] - tip_e)) < 1e-4 * 0.1          # the rod converges on the same cantilever
