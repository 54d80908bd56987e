"""ctr-design: design calculations for the stenting concentric-tube robot, from the command line.

SI units in and out (m, Pa, N, rad, 1/m).  Sub-commands:

  beam   the large-deflection guide-wire cantilever (seed 000 Appendix, ctr_kinematics.beam):
         --tip-angle -> the load that bends the wire to that tip angle; --force (P) or --force-magnitude
         (|F|) -> the tip angle and position that load produces.
  pair   a tube pair: stiffness ratio and dominating-stiffness check (seed 000 Assumption 2), torsional
         coupling c = (1 + nu) k1 k2 and L sqrt(c), snap-through (seed 001 eq. 66).

`--json` prints one JSON object (machine output); otherwise a readable table.  Exit code 0 on success,
2 on bad input (with a one-line message on stderr naming the bound).

Examples:
  ctr-design beam --length 5e-3 --diameter 70e-6 --youngs-modulus 57.85e9 --tip-angle 0.35 --n 1.5
  ctr-design pair --outer-od 0.55e-3 --outer-id 0.25e-3 --inner-od 0.2e-3 --inner-id 0.1e-3 \\
                  --youngs-modulus 57.85e9 --curvature 104.7 --length 5e-3
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from .torsion import Tube, check_pair, two_tube_tip_twists, MAX_L_SQRT_C

__all__ = ["main", "build_parser", "beam_report", "pair_report"]


def beam_report(length, diameter, youngs_modulus, n, tip_angle=None, force=None, force_magnitude=None,
                inner_diameter=0.0) -> dict:
    """The beam sub-command's figures as a dict (SI units; see `ctr-design beam --help`).

    Exactly one of tip_angle [rad], force (P [N], the component of seed 000 eq. A9, normal to the clamp
    tangent) or force_magnitude (|F| = |P| sqrt(1 + n^2) [N]) must be given.  Clamp frame at the wire's
    clamp: x along the clamp tangent, the load F = P (-n, 1) (Howell's sign, n > 0 points back to the clamp).
    """
    from . import beam

    given = [v is not None for v in (tip_angle, force, force_magnitude)]
    if sum(given) != 1:
        raise ValueError("give exactly one of --tip-angle, --force, --force-magnitude")
    if not (math.isfinite(youngs_modulus) and youngs_modulus > 0):
        raise ValueError(f"--youngs-modulus must be a finite value > 0 [Pa], got {youngs_modulus}")
    EI = youngs_modulus * Tube.second_moment(diameter, inner_diameter)
    if tip_angle is not None:
        c = beam.solve_cantilever(length, EI, tip_angle, n)
    else:
        if force is None:
            if not (math.isfinite(force_magnitude) and force_magnitude >= 0):
                raise ValueError(f"--force-magnitude must be a finite value >= 0 [N], got {force_magnitude}")
            if not math.isfinite(n):
                raise ValueError(f"--n must be finite, got {n}")
            force = force_magnitude / math.sqrt(1.0 + n * n)
        c = beam.cantilever_from_load(length, EI, force, n)
    tip = [float(v) for v in c.tip]
    return {
        "length_m": float(c.length),
        "EI_Nm2": float(c.EI),
        "n": float(c.n),
        "tip_angle_rad": float(c.tip_angle),
        "P_N": float(c.P),
        "force_magnitude_N": float(c.magnitude),
        "force_N": [float(v) for v in c.force],
        "tip_m": tip,
    }


def pair_report(outer_od, outer_id, inner_od, inner_id, youngs_modulus, curvature, length, inner_curvature=None,
                inner_youngs_modulus=None, nu=0.3, dominance_tolerance=0.05) -> dict:
    """The pair sub-command's figures as a dict (SI units; see `ctr-design pair --help`)."""
    k_in = curvature if inner_curvature is None else inner_curvature
    E_in = youngs_modulus if inner_youngs_modulus is None else inner_youngs_modulus
    outer = Tube.from_geometry(youngs_modulus, outer_od, outer_id, curvature, length)
    inner = Tube.from_geometry(E_in, inner_od, inner_id, k_in, length)
    d = check_pair(outer, inner, length, nu=nu, dominance_tolerance=dominance_tolerance)
    out = {
        "outer_EI_Nm2": outer.stiffness,
        "inner_EI_Nm2": inner.stiffness,
        "stiffness_ratio": d.stiffness_ratio,
        "dominating": d.dominating,
        "dominance_threshold_ratio": d.dominance_threshold,
        "dominance_tolerance": d.dominance_tolerance,
        "curvature_deviation": d.curvature_deviation,
        "dominance_rule": (
            "dominating if the worst-case deviation of the pair's combined curvature (seed 001 eq. 7) from the "
            "outer tube's precurvature, (|k_out| + |k_in|) / ((1 + ratio) max|k|), is <= the tolerance"),
        "nu": nu,
        "c_per_m2": d.c,
        "L_sqrt_c": d.L_sqrt_c,
        "snap_through_possible": d.snap_through,
        "snap_through_limit": math.pi / 2,
        "critical_length_m": (math.pi / (2 * math.sqrt(d.c))) if d.c > 0 else None,
    }
    if d.L_sqrt_c <= MAX_L_SQRT_C:
        out["tip_twists_at_alpha0_pi_rad"] = [float(v) for v in two_tube_tip_twists(math.pi, d.L_sqrt_c)]
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ctr-design",
        description="Design calculations for the stenting concentric-tube robot. SI units in and out.",
        epilog="Example: ctr-design beam --length 5e-3 --diameter 70e-6 --youngs-modulus 57.85e9 "
               "--tip-angle 0.35 --n 1.5")
    sub = p.add_subparsers(dest="command", required=True, metavar="{beam,pair}")

    b = sub.add_parser(
        "beam", help="guide-wire cantilever: load for a tip angle, or tip angle for a load",
        description="Exact large-deflection cantilever (seed 000 Appendix, Howell's sign F = P(-n, 1) in the "
                    "clamp frame; n > 0 points back towards the clamp). Give exactly one of --tip-angle, --force, "
                    "--force-magnitude.")
    b.add_argument("--length", type=float, required=True, metavar="M", help="free wire length [m]")
    b.add_argument("--diameter", type=float, required=True, metavar="M", help="wire (or tube outer) diameter [m]")
    b.add_argument("--inner-diameter", type=float, default=0.0, metavar="M",
                   help="tube inner diameter [m] (default 0: solid wire)")
    b.add_argument("--youngs-modulus", type=float, required=True, metavar="PA", help="Young's modulus E [Pa]")
    b.add_argument("--n", type=float, required=True, metavar="RATIO",
                   help="load direction ratio n_F [1]: F = P(-n, 1) in the clamp frame")
    g = b.add_mutually_exclusive_group(required=True)
    g.add_argument("--tip-angle", type=float, metavar="RAD", help="tip angle theta_L relative to the clamp [rad]")
    g.add_argument("--force", type=float, metavar="N",
                   help="load component P [N] normal to the clamp tangent (seed 000 eq. A9)")
    g.add_argument("--force-magnitude", type=float, metavar="N", help="load magnitude |F| = |P| sqrt(1+n^2) [N]")
    b.add_argument("--json", action="store_true", help="print one JSON object (SI units)")

    q = sub.add_parser(
        "pair", help="tube pair: stiffness ratio, dominance, torsional snap-through",
        description="Tube-pair design check: stiffness ratio EI_out/EI_in and dominating stiffness (seed 000 "
                    "Assumption 2), torsional coupling c = (1+nu) |k_out k_in| and L sqrt(c) (seed 001 eq. 56), "
                    "snap-through possible if L sqrt(c) > pi/2 (seed 001 eq. 66).")
    q.add_argument("--outer-od", type=float, required=True, metavar="M", help="outer tube outer diameter [m]")
    q.add_argument("--outer-id", type=float, required=True, metavar="M", help="outer tube inner diameter [m]")
    q.add_argument("--inner-od", type=float, required=True, metavar="M", help="inner tube/wire outer diameter [m]")
    q.add_argument("--inner-id", type=float, default=0.0, metavar="M",
                   help="inner tube inner diameter [m] (default 0: solid wire)")
    q.add_argument("--youngs-modulus", type=float, required=True, metavar="PA",
                   help="Young's modulus E [Pa] (both tubes unless --inner-youngs-modulus)")
    q.add_argument("--inner-youngs-modulus", type=float, default=None, metavar="PA",
                   help="inner member's Young's modulus [Pa] (default: --youngs-modulus)")
    q.add_argument("--curvature", type=float, required=True, metavar="PER_M",
                   help="precurvature 1/r [1/m] (both tubes unless --inner-curvature)")
    q.add_argument("--inner-curvature", type=float, default=None, metavar="PER_M",
                   help="inner member's precurvature [1/m] (default: --curvature; 0 for a straight wire)")
    q.add_argument("--length", type=float, required=True, metavar="M", help="overlap length L of the curved parts [m]")
    q.add_argument("--nu", type=float, default=0.3, metavar="RATIO",
                   help="Poisson's ratio [1] (GJ = EI/(1+nu)); default 0.3")
    q.add_argument("--dominance-tolerance", type=float, default=0.05, metavar="FRACTION",
                   help="largest relative curvature deviation for a dominating pair [1]; default 0.05")
    q.add_argument("--json", action="store_true", help="print one JSON object (SI units)")
    return p


def _table(d: dict) -> str:
    lines = []
    for k, v in d.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        elif isinstance(v, list):
            v = "[" + ", ".join(f"{x:.6g}" for x in v) + "]"
        lines.append(f"{k:32s} {v}")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run ctr-design with argv (default sys.argv[1:]); returns the process exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help (0) or a usage error (2); argparse already printed
        return int(exc.code or 0)
    try:
        if args.command == "beam":
            out = beam_report(args.length, args.diameter, args.youngs_modulus, args.n, tip_angle=args.tip_angle,
                              force=args.force, force_magnitude=args.force_magnitude,
                              inner_diameter=args.inner_diameter)
        else:
            out = pair_report(args.outer_od, args.outer_id, args.inner_od, args.inner_id, args.youngs_modulus,
                              args.curvature, args.length, inner_curvature=args.inner_curvature,
                              inner_youngs_modulus=args.inner_youngs_modulus, nu=args.nu,
                              dominance_tolerance=args.dominance_tolerance)
    except ValueError as exc:
        print(f"ctr-design {args.command}: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out) if args.json else _table(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
