"""Benchmark of the in-vessel force estimate on RENDERED through-hole frames (issue 19, acceptance 4).

The frames (ctr_sim.hole_frames.through_hole_frames: 6 sequences of 8, seed 0): the harness's world punctured by a
stage poke, then poses with the wire through the hole, the stage placed for a true load sweeping -10..+10 mN at the
hole, 0.3-3 mm inserted, the angle tube at 8-34 deg; each rendered by the microscope's renderer (defects and noise of
microscope.yaml) and segmented by vision's pipeline as the suite runs it in ORIENT / ADVANCE (the hole handed over
when its kinked fit sees one).  Per frame, in each sequence's order (the estimators that track a frame to the next
see the frames as the node would), three estimators, each fed the same observation:
  - in-vessel: ctr_force.pipeline.ForcePipeline as the force node builds it from force_node.yaml and suite.yaml
    (through_hole every_frame: ctr_force.hole_fit.estimate_force_in_vessel with l_in's track and vision's inserted
    length, its fallbacks as shipped), the node's estimate and covariance (goal: median time <= 3 ms);
  - in-vessel, no clamp term: the same without the exit angle's share of the covariance (vessel_exit_angle_std_rad
    0; the suite ships the node's default): the same estimate, one fit fewer, the narrower band;
  - whole wire: the same pipeline with through_hole and free_clamp off (seed 000's tip-loaded wire under the hole
    prior: no hole);
  - search: ctr_force.sensing.estimate_force_through_hole (the previous search over through-hole fits, 1-D in l_in)
    with the same prior and noise, l_in hinted by its own track (the last l_in plus the feed), published as the
    pipeline publishes a fit (ctr_force.pipeline.published, l_in's share of the variance added).
Against the world's truth: the normal component of the load along (-sin theta, cos theta), theta the true tip angle
(as ctr_sim.report's force_band_coverage), and |F|.  Printed per estimator: wall time per frame median / p95 [ms];
normal-component error |F_n - F_n,true| median / p95 [mN] over the valid estimates; |F|'s relative error p95 over
the valid frames with a true load >= 1 mN; the share of the frames whose 95 % band (1.96 sigma of the published
covariance along that normal) holds the true normal load (an invalid estimate holds nothing); the share of valid
estimates; the frames whose estimate has the opposite sign to a true normal load of at least 0.5 mN; the median of
|error| / sigma.  Beside them: vision's exit-angle error (RMS, with and without the hole handed over), the error
source that dominates (the clamp: a turn delta moves the load at H by about 1.2 x 3 EI delta / s_H^2).
``--frames-table`` also prints each frame: truth, vision's errors (exit angle, hole, inserted length) and each
estimate.
Run: python bench/bench_force_rendered.py [--sequences 6] [--per-sequence 8] [--seed 0] [--frames-table]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("ctr_common", "ctr_kinematics", "ctr_force", "ctr_vision", "ctr_control", "ctr_sim"):
    if str(_ROOT / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / _pkg))

from ctr_force.pipeline import ForceConfig, ForceOutput, ForcePipeline, published  # noqa: E402
from ctr_force.sensing import estimate_force_through_hole, observation_to_clamp_frame  # noqa: E402
from ctr_sim.closed_loop import force_parameters  # noqa: E402
from ctr_sim.hole_frames import run_estimates, through_hole_frames  # noqa: E402

BAND_Z = 1.96          # the 95 % band of a normal estimate (ctr_sim.report.BAND_Z)
GOAL_MS = 3.0          # issue 19: the in-vessel estimator's median time per frame
SCORED = 1e-3          # [N] |F| above which the relative magnitude error is scored
SIGN_MIN = 0.5e-3      # [N] |true normal| above which an estimate of the opposite sign is counted


def shipped_pipeline(EI: float, **overrides) -> ForcePipeline:
    """The force node's pipeline as the suite builds it (force_node.yaml under suite.yaml), overrides applied."""
    return ForcePipeline(ForceConfig.from_parameters(force_parameters(overrides=overrides), EI))


class SearchEstimator:
    """The previous search (sensing.estimate_force_through_hole) with the pipeline's hole prior and noise, l_in
    hinted by its own track; ``estimate(obs, length, mode)`` as ForcePipeline's (ForceOutput, frame O)."""

    def __init__(self, EI: float):
        self.pipe = shipped_pipeline(EI)     # its configuration and prior
        self.last = None                     # (length [m], l_in [m]) of the last valid search

    def estimate(self, obs, length, mode) -> ForceOutput:
        cfg = self.pipe.cfg
        th1 = obs.exit_angle
        th_rel, tip_a, cl_a = observation_to_clamp_frame(obs.exit, th1, obs.tip_angle, tip=obs.tip,
                                                         centerline=obs.centerline)
        hint = None if self.last is None else max(self.last[1] + length - self.last[0], 0.0)
        try:
            hr = estimate_force_through_hole(length, cfg.EI, th_rel, tip_a, cl_a, noise_std=cfg.noise,
                                             prior=lambda th_h: self.pipe.prior(th1, th_h, True),
                                             inserted_hint=hint, contact_sigma=cfg.contact_sigma)
        except ValueError as err:
            return ForceOutput(False, f"search: {err}")
        if not hr.estimate.valid:
            return ForceOutput(False, hr.estimate.reason)
        self.last = (length, hr.inserted_length)
        return published(hr.estimate, "through hole (search)", th1, hr.normal_force_var_length, hr.inserted_length)


ESTIMATORS = {
    "in-vessel (shipped)": lambda EI: shipped_pipeline(EI),
    "in-vessel, no clamp term": lambda EI: shipped_pipeline(EI, vessel_exit_angle_std_rad=0.0),
    "whole wire (no hole)": lambda EI: shipped_pipeline(EI, through_hole="off", free_clamp="off"),
    "search (previous)": SearchEstimator,
}


def run_estimator(make, frames, EI) -> list[dict]:
    """Each frame's row for the estimator ``make(EI)`` (a fresh one per sequence, the frames in order,
    ctr_sim.hole_frames.run_estimates): valid, time [s], normal [N] (along the true tip normal), sigma [N] along it,
    magnitude [N], reason, l_in [m]."""
    rows = []
    for f, (out, seconds) in zip(frames, run_estimates(frames, lambda: make(EI))):
        row = dict(valid=False, time=seconds, normal=math.nan, sigma=math.nan, magnitude=math.nan,
                   reason=f.vision.get("reason", "") if out is None else out.reason, inserted=math.nan)
        if out is not None and out.valid:
            nrm = np.array([-math.sin(f.tip_angle), math.cos(f.tip_angle)])
            row.update(valid=True, normal=float(out.force @ nrm),
                       sigma=math.sqrt(max(float(nrm @ out.covariance @ nrm), 0.0)),
                       magnitude=float(out.magnitude), inserted=float(out.inserted_length))
        rows.append(row)
    return rows


def statistics(rows, frames) -> dict:
    """The printed figures of one estimator's rows (module docstring); errors [N], times [s]."""
    t = np.array([r["time"] for r in rows if math.isfinite(r["time"])])
    ok = [(r, f) for r, f in zip(rows, frames) if r["valid"]]
    err = np.array([abs(r["normal"] - f.normal) for r, f in ok])
    rel = np.array([abs(r["magnitude"] - f.magnitude) / f.magnitude for r, f in ok if f.magnitude >= SCORED])
    covered = [r["valid"] and abs(r["normal"] - f.normal) <= BAND_Z * r["sigma"] for r, f in zip(rows, frames)]
    flips = sum(1 for r, f in ok if abs(f.normal) >= SIGN_MIN and r["normal"] * f.normal < 0.0)

    def pct(x, q):
        return float(np.percentile(x, q)) if len(x) else math.nan

    return dict(time_median=pct(t, 50), time_p95=pct(t, 95), err_median=pct(err, 50), err_p95=pct(err, 95),
                rel_p95=pct(rel, 95), coverage=float(np.mean(covered)), valid=len(ok) / len(rows), flips=flips,
                z_median=pct(np.array([abs(r["normal"] - f.normal) / r["sigma"] for r, f in ok if r["sigma"] > 0]),
                             50))


def frames_table(frames, results) -> None:
    """Each frame: truth, vision's errors and each estimator's normal estimate +- sigma [mN]."""
    names = list(results)
    print("  seq/frame kind     F_n,true |F|   l_in  s_H   exit err  hole err  l_in err  | " +
          " | ".join(f"{n[:12]:>12s}" for n in names) + "   [mN, mm, deg, um]")
    for k, f in enumerate(frames):
        v = f.vision
        if v["valid"]:
            ex = f"{math.degrees(v['exit_angle'] - f.exit_angle):+6.2f}"
            he = "    -   " if v["hole"] is None else f"{np.linalg.norm(v['hole'] - f.hole) * 1e6:6.0f}  "
            ie = "    -   " if v["inserted_length"] is None else \
                f"{(v['inserted_length'] - f.inserted_length) * 1e6:+6.0f}  "
        else:
            ex, he, ie = "  inv.", "    -   ", "    -   "
        cells = []
        for n in names:
            r = results[n][k]
            cells.append(f"{r['normal'] * 1e3:+6.2f}+-{r['sigma'] * 1e3:4.2f}" if r["valid"] else f"{'invalid':>12s}")
        print(f"  {f.sequence}/{f.index}       {f.kind:8s} {f.normal * 1e3:+6.2f} {f.magnitude * 1e3:5.2f} "
              f"{f.inserted_length * 1e3:5.2f} {f.loaded_length * 1e3:5.2f}  {ex}    {he}  {ie}  | "
              + " | ".join(cells))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=6)
    ap.add_argument("--per-sequence", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames-table", action="store_true", help="print every frame")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    frames = list(through_hole_frames(a.sequences, a.per_sequence, seed=a.seed))
    t_frames = time.perf_counter() - t0
    from ctr_sim.closed_loop import ClosedLoop
    EI = ClosedLoop().robot.wire_EI
    results = {name: run_estimator(make, frames, EI) for name, make in ESTIMATORS.items()}
    seen = sum(f.vision["valid"] for f in frames)
    holes = sum(f.vision["valid"] and f.vision["hole"] is not None for f in frames)
    print(f"in-vessel force on rendered through-hole frames: {len(frames)} frames ({a.sequences} sequences, seed "
          f"{a.seed}; rendered and segmented in {t_frames:.1f} s), true normal load "
          f"{min(f.normal for f in frames) * 1e3:+.1f}..{max(f.normal for f in frames) * 1e3:+.1f} mN, l_in "
          f"{min(f.inserted_length for f in frames) * 1e3:.2f}-{max(f.inserted_length for f in frames) * 1e3:.2f} "
          f"mm; vision valid {seen}, with a hole {holes}")
    print(f"  {'estimator':22s}  time median / p95 [ms]   |F_n error| median / p95 [mN]   |F| rel. error p95 "
          f"(>= 1 mN)   95 % band holds   valid   opposite sign   |error| / sigma median")
    stats = {}
    for name, rows in results.items():
        s = stats[name] = statistics(rows, frames)
        print(f"  {name:22s}  {s['time_median'] * 1e3:7.3f} / {s['time_p95'] * 1e3:7.3f}        "
              f"{s['err_median'] * 1e3:6.3f} / {s['err_p95'] * 1e3:6.3f}                 {100 * s['rel_p95']:6.1f} %"
              f"                 {100 * s['coverage']:5.1f} %      {100 * s['valid']:5.1f} %  {s['flips']:3d}"
              f"             {s['z_median']:.2f}")
    for label, sel in (("with its hole", True), ("without", False)):
        ex = [math.degrees(f.vision["exit_angle"] - f.exit_angle) for f in frames
              if f.vision["valid"] and (f.vision["hole"] is not None) == sel]
        if ex:
            print(f"  vision's exit angle error {label}: RMS {math.sqrt(np.mean(np.square(ex))):.2f} deg over "
                  f"{len(ex)} frames (largest {max(ex, key=abs):+.2f} deg)")
    goal = stats["in-vessel (shipped)"]["time_median"]
    print(f"  goal <= {GOAL_MS:g} ms median, in-vessel: {'met' if goal <= GOAL_MS * 1e-3 else 'NOT met'} "
          f"({goal * 1e3:.3f} ms)")
    if a.frames_table:
        frames_table(frames, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
