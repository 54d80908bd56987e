"""The Python side of a compiled real-time node (pure: no rclpy).

A node whose 1 kHz tick is compiled (ctr_common/include/ctr_common/rt.hpp: the tick, its taker and its
publisher threads) keeps its parameters, services, diagnostics and 50 Hz work in Python.  This module turns what
the compiled side counts into the node's diagnostics: the drops per input and cause (``DropBridge``), and the
loop's rate and period p99 over the last second from its tick times (``loop_rate``, by the one estimator
ctr_common.deadline.window_stats).
"""
from __future__ import annotations

import math

from ctr_common.deadline import window_stats


def loop_rate(stats: dict, window_s: float = 1.0) -> tuple[float, float]:
    """(achieved rate [Hz], period p99 [s]) over the last ``window_s`` of a compiled loop's ``loop_stats()``."""
    return window_stats(stats["times"], stats["now"], window_s)


def loop_values(stats: dict) -> dict:
    """Diagnostics key/values of a compiled loop's ``loop_stats()``: rate, p99, late ticks, lost periods, the
    longest period since start [s], gaps over 5 ms, the thread's scheduling."""
    rate, p99 = loop_rate(stats)
    return {"loop_rate_hz": f"{rate:.2f}", "loop_period_p99_s": f"{p99:.6f}",
            "late_ticks": int(stats["late_ticks"]), "lost_ticks": int(stats["lost_periods"]),
            "loop_errors": int(stats["errors"]), "loop_period_max_s": f"{float(stats['max_period']):.6f}",
            "loop_gaps_over_5ms": len(stats["gaps"]), "realtime": stats["realtime"]}


def publisher_values(stats: dict) -> dict:
    """Diagnostics key/values of ``publisher_stats()``: per topic, samples the tick offered, published,
    overwritten before the publisher thread sent them, lost to a busy slot, and rcl errors."""
    out = {}
    for topic, c in stats.items():
        for key in ("offered", "published", "overwritten", "busy", "errors"):
            out[f"publish.{topic}.{key}"] = int(c[key])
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
    if not p or not math.isfinite(p):
        raise ValueError("rcl entity has no address (destroyed?)")
    return p
