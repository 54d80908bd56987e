"""The Python side of a compiled real-time node (pure: no rclpy).

A node whose 1 kHz tick is compiled (ctr_common/include/ctr_common/rt.hpp: the tick, its taker and its
publisher threads) keeps its parameters, services, diagnostics and 50 Hz work in Python.  This module turns what
the compiled side counts into the node's diagnostics: the drops per input and cause (``DropBridge``), and the
loop's rate and period p99 over the last second from its tick times (``loop_rate``, by the one estimator
ctr_common.deadline.window_stats).
"""
from __future__ import annotations

import json
import math

from ctr_common.deadline import window_stats


def loop_rate(stats: dict, window_s: float = 1.0) -> tuple[float, float]:
    """(achieved rate [Hz], period p99 [s]) over the last ``window_s`` of a compiled loop's ``loop_stats()``."""
    return window_stats(stats["times"], stats["now"], window_s)


def loop_values(stats: dict) -> dict:
    """Diagnostics key/values of a compiled loop's ``loop_stats()``: rate and p99 over the last second, late
    ticks, lost periods, the thread's scheduling, and the whole run's figures (``loop_run.*``: rate, late periods,
    p99, longest period, gaps over 5 ms as JSON [[end time on CLOCK_MONOTONIC, length], ...]), which the soak
    judges by the loop criterion (``loop_criterion``)."""
    rate, p99 = loop_rate(stats)
    run = whole_run(stats)
    return {"loop_rate_hz": f"{rate:.2f}", "loop_period_p99_s": f"{p99:.6f}",
            "late_ticks": int(stats["late_ticks"]), "lost_ticks": int(stats["lost_periods"]),
            "loop_errors": int(stats["errors"]), "loop_period_max_s": f"{float(stats['max_period']):.6f}",
            "loop_gaps_over_5ms": len(stats["gaps"]), "realtime": stats["realtime"],
            "loop_run.rate_hz": f"{run['rate_hz']:.4f}", "loop_run.late_periods": run["late_periods"],
            "loop_run.p99_s": f"{run['p99_s']:.6f}", "loop_run.max_s": f"{run['max_s']:.6f}",
            "loop_run.ticks": run["ticks"], "loop_run.seconds": f"{run['seconds']:.3f}",
            "loop_run.first": f"{run['first']:.6f}", "loop_run.last": f"{run['last']:.6f}",
            "loop_run.gaps": json.dumps([[round(t, 6), round(g, 6)] for t, g in run["gaps"]]),
            "loop_run.hist": json.dumps(run["hist"]), "loop_run.bin": run["bin"]}


def whole_run_from_values(values: dict) -> dict:
    """``whole_run``'s dict back from a node's diagnostics key/values (``loop_values``)."""
    return {"rate_hz": float(values["loop_run.rate_hz"]), "late_periods": int(values["loop_run.late_periods"]),
            "p99_s": float(values["loop_run.p99_s"]), "max_s": float(values["loop_run.max_s"]),
            "gaps": [tuple(g) for g in json.loads(values["loop_run.gaps"])], "ticks": int(values["loop_run.ticks"]),
            "seconds": float(values["loop_run.seconds"]), "first": float(values["loop_run.first"]),
            "last": float(values["loop_run.last"]),
            "hist": {int(k): int(v) for k, v in json.loads(values["loop_run.hist"]).items()},
            "bin": float(values["loop_run.bin"])}


def publisher_values(stats: dict) -> dict:
    """Diagnostics key/values of ``publisher_stats()``: per topic, samples the tick offered, published,
    overwritten before the publisher thread sent them, lost to a busy slot, and rcl errors; with a record tap
    (ctr_common.tap) its name, the messages written into it and those too large for its slots."""
    out = {}
    for topic, c in stats.items():
        for key in ("offered", "published", "overwritten", "busy", "errors", "tap_written", "tap_too_big"):
            if key in c:
                out[f"publish.{topic}.{key}"] = int(c[key])
        if "tap" in c:
            out[f"publish.{topic}.tap"] = str(c["tap"])
    return out


def publisher_lost(stats: dict) -> int:
    """Samples the tick produced that never reached rcl_publish (overwritten, busy slot, rcl error)."""
    return sum(int(c["overwritten"]) + int(c["busy"]) + int(c["errors"]) for c in stats.values())


class DropBridge:
    """Copies a compiled node's drop counts into its ctr_common.node_util.Diagnostics counters (same keys as a
    Python node's: ``<topic>.accepted``, ``<topic>.dropped_<cause>``) and logs one throttled line per cause with
    the compiled side's last detail.  ``sync()`` at each diagnostics period (and wherever a count is read)."""

    def __init__(self, diag, source, logger=None, topics=()):
        self.diag, self.source, self.logger = diag, source, logger
        for topic in topics:  # listed (zero counts) from the start, as a Python node's inputs are
            diag.counter(topic)

    def sync(self) -> None:
        drops, accepted = self.source()
        for topic, n in accepted.items():
            self.diag.counter(topic).accepted = int(n)
        for topic, causes in drops.items():
            counter = self.diag.counter(topic)
            for cause, (n, detail) in causes.items():
                new = int(n) - counter.counts.get(cause, 0)
                if new > 0 and counter.add(cause, new) and self.logger is not None:
                    self.logger.warning(f"dropped message on '{topic}': {cause}: {detail} (counted in diagnostics; "
                                        f"logged at most every 5 s per cause)")


def pointer(entity) -> int:
    """The address of the rcl entity behind an rclpy handle (rclpy's ``handle.pointer``): what the compiled
    side takes and publishes through."""
    p = int(entity.pointer)
    if not p:
        raise ValueError("rcl entity has no address (destroyed?)")
    return p


def _p99(hist: dict, bin_s: float) -> float:
    """The 99th percentile [s] of a period histogram {bin index: count} (the bin's upper edge: never below)."""
    n = sum(hist.values())
    if not n:
        return math.nan
    acc = 0
    for i in sorted(hist):
        acc += hist[i]
        if acc >= 0.99 * n:
            return (i + 1) * bin_s
    return math.nan


def whole_run(stats: dict) -> dict:
    """Whole-run figures of a compiled loop's ``loop_stats()``: rate [Hz] (ticks - 1 over the time from the first
    to the last tick), late periods (over 1.1 periods), period p99 and max [s] (p99 from the period histogram,
    resolution ``hist_bin``), gaps [(end time [monotonic s], length [s])] over 5 ms, ticks, seconds, first and last
    tick times [monotonic s] and the histogram itself ({bin: count}, ``bin`` [s]) for ``between``."""
    times = stats["times"]
    ticks = int(stats["ticks"])
    first, last = float(stats["first"]), (float(times[-1]) if len(times) else math.nan)
    dur = last - first
    hist = {i: int(c) for i, c in enumerate(stats["hist"]) if c}
    b = float(stats["hist_bin"])
    return {"rate_hz": (ticks - 1) / dur if ticks > 1 and dur > 0 else 0.0, "late_periods": int(stats["late_periods"]),
            "p99_s": _p99(hist, b), "max_s": float(stats["max_period"]), "gaps": [tuple(g) for g in stats["gaps"]],
            "ticks": ticks, "seconds": dur, "first": first, "last": last, "hist": hist, "bin": b}


def between(a: dict, b: dict) -> dict:
    """The figures of a loop over the interval between two ``whole_run`` snapshots a (earlier) and b: what a run of
    that interval alone would give (the longest period: the longest gap in it, else b's p99 bound)."""
    hist = {i: c - a["hist"].get(i, 0) for i, c in b["hist"].items() if c - a["hist"].get(i, 0) > 0}
    ticks = b["ticks"] - a["ticks"]
    dur = b["last"] - a["last"]
    gaps = [g for g in b["gaps"] if a["last"] < g[0] <= b["last"]]
    top = max(hist, default=0)
    return {"rate_hz": ticks / dur if dur > 0 else 0.0, "late_periods": b["late_periods"] - a["late_periods"],
            "p99_s": _p99(hist, b["bin"]), "max_s": max([g for _, g in gaps], default=(top + 1) * b["bin"]),
            "gaps": gaps, "ticks": ticks, "seconds": dur, "first": a["last"], "last": b["last"], "hist": hist,
            "bin": b["bin"]}


def loop_criterion(loop: dict, reference: dict, period_s: float = 1e-3) -> dict:
    """The loop criterion of a compiled 1 kHz loop against the empty reference loop of the same run (both
    ``whole_run`` dicts): whole-run rate within 0.02 % of 1/period, beyond what the reference lost below it;
    late periods at most 1.5 x the reference's + 10; period p99 at most 1.05 periods, plus the reference's own
    excess over 1.05 periods; no gap over 5 ms that the reference does not show within 5 ms of the same time.
    Returns {point: (holds, text)} and "all".

    Why the reference enters the rate and the p99: they measure the virtual machine as much as the loop.  When
    the hypervisor holds the vCPUs, the empty loop of the same run loses ticks and shows a longer p99 too (the
    reference of a 10-minute soak has itself fallen more than 0.02 % short of 1 kHz); only what the loop adds to
    that is the loop's."""
    f = 1.0 / period_s
    ref_gaps = [t for t, _ in reference["gaps"]]
    inside = [(t, g) for t, g in loop["gaps"] if reference["first"] <= t <= reference["last"] + 0.005]
    unmatched = [(t, g) for t, g in inside if not any(abs(t - r) <= 0.005 for r in ref_gaps)]
    rate_tol = 2e-4 * f + max(0.0, f - reference["rate_hz"])
    p99_limit = 1.05 * period_s + max(0.0, reference["p99_s"] - 1.05 * period_s)
    out = {
        "rate": (abs(loop["rate_hz"] - f) <= rate_tol,
                 f"whole-run rate {loop['rate_hz']:.3f} Hz (within 0.02 % of {f:g} beyond the reference's "
                 f"{reference['rate_hz']:.3f} Hz: {f - rate_tol:.3f}-{f + rate_tol:.3f})"),
        "late": (loop["late_periods"] <= 1.5 * reference["late_periods"] + 10,
                 f"late periods (> {1.1 * period_s * 1e3:.2f} ms) {loop['late_periods']} vs reference "
                 f"{reference['late_periods']} (limit {1.5 * reference['late_periods'] + 10:.0f})"),
        "p99": (loop["p99_s"] <= p99_limit,
                f"period p99 {loop['p99_s'] * 1e3:.3f} ms (limit {p99_limit * 1e3:.3f} ms; reference "
                f"{reference['p99_s'] * 1e3:.3f} ms)"),
        "gaps": (not unmatched,
                 f"{len(inside)} gaps > 5 ms (longest {loop['max_s'] * 1e3:.2f} ms), {len(unmatched)} without a "
                 f"reference gap within 5 ms; reference {len(reference['gaps'])} gaps, longest "
                 f"{reference['max_s'] * 1e3:.2f} ms"),
    }
    out["all"] = (all(v[0] for v in out.values()), "the loop criterion " + ("holds" if all(v[0] for v in out.values())
                                                                             else "does NOT hold"))
    return out
