"""Input validation shared by every node (pure: no rclpy).

A node that receives a malformed message drops it, counts it under a cause, and logs one throttled line per
cause (docs/architecture.md "Topics"). The checks raise InputError(cause, detail); DropCounter keeps the counts.
"""
from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence

import numpy as np


class InputError(ValueError):
    """A rejected input. `cause` is a short stable key for diagnostics (e.g. 'nan', 'stale'); str() explains."""

    def __init__(self, cause: str, detail: str):
        super().__init__(f"{cause}: {detail}")
        self.cause = cause
        self.detail = detail


def require_finite(name: str, *values) -> None:
    """Raise InputError('non_finite') if any value (scalars or arrays) is NaN or infinite."""
    for v in values:
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise InputError("non_finite", f"{name} has a NaN or infinite value")


def require_frame(header, *accepted: str) -> None:
    """Raise InputError('bad_frame') unless header.frame_id is one of ``accepted``."""
    if header.frame_id not in accepted:
        raise InputError("bad_frame", f"frame_id is {header.frame_id!r}, expected "
                         + " or ".join(repr(a) for a in accepted))


def require_in_order(stamp_s: float, previous_s: float | None) -> None:
    """Raise InputError('out_of_order') if stamp_s [s] is older than the previous accepted stamp (None: none)."""
    if previous_s is not None and stamp_s < previous_s:
        raise InputError("out_of_order", f"stamp {stamp_s:.6f} s is older than the previous one ({previous_s:.6f} s)")


def require_covariance(name: str, cov, rel_tol: float = 1e-9) -> np.ndarray:
    """A 2x2 (or n x n) covariance as an array; InputError('non_finite' / 'non_psd') unless it is finite,
    symmetric (to rel_tol of its scale) and positive semi-definite (eigenvalues >= -rel_tol * scale)."""
    c = np.asarray(cov, dtype=float)
    n = int(round(math.sqrt(c.size)))
    if n * n != c.size:
        raise InputError("bad_size", f"{name} has {c.size} values, not a square matrix")
    c = c.reshape(n, n)
    require_finite(name, c)
    scale = float(np.max(np.abs(c))) if c.size else 0.0
    if np.max(np.abs(c - c.T)) > rel_tol * max(scale, 1e-300):
        raise InputError("non_psd", f"{name} is not symmetric")
    if np.any(np.diag(c) < 0.0) or np.linalg.eigvalsh(0.5 * (c + c.T)).min() < -rel_tol * scale:
        raise InputError("non_psd", f"{name} is not positive semi-definite")
    return c


def stamp_seconds(sec: int, nanosec: int) -> float:
    """builtin_interfaces/Time fields -> seconds (float)."""
    return float(sec) + 1e-9 * float(nanosec)


def check_stamp(stamp_s: float, now_s: float, max_age_s: float, max_future_s: float = 0.05) -> None:
    """Raise InputError('stale' / 'future' / 'no_stamp') for a stamp older than max_age_s or ahead of now.

    Both times in seconds on the same clock (ROS time). A zero stamp counts as missing.
    """
    if not math.isfinite(stamp_s) or stamp_s <= 0.0:
        raise InputError("no_stamp", "header stamp is zero or invalid")
    age = now_s - stamp_s
    if age > max_age_s:
        raise InputError("stale", f"stamp is {age * 1e3:.1f} ms old (limit {max_age_s * 1e3:.1f} ms)")
    if age < -max_future_s:
        raise InputError("future", f"stamp is {-age * 1e3:.1f} ms in the future (limit {max_future_s * 1e3:.1f} ms)")


def joint_map(names: Sequence[str], values: Sequence[float], required: Iterable[str],
              field: str = "position") -> dict[str, float]:
    """Pair JointState names with one of its value arrays; every `required` joint must be there and finite.

    Unknown extra joints are allowed (a hardware driver may publish more). Raises InputError on duplicate names,
    a length mismatch, a missing joint, or a non-finite value.
    """
    names = list(names)
    if len(set(names)) != len(names):
        raise InputError("bad_names", "duplicate joint names")
    if len(values) != len(names):
        raise InputError("bad_size", f"{len(names)} names but {len(values)} {field} values")
    out = {}
    lookup = dict(zip(names, values))
    for j in required:
        if j not in lookup:
            raise InputError("missing_joint", f"joint '{j}' missing from {field}")
        v = float(lookup[j])
        if not math.isfinite(v):
            raise InputError("non_finite", f"{field} of '{j}' is not finite")
        out[j] = v
    return out


class DropCounter:
    """Counts dropped inputs per cause and decides when a cause deserves a log line (at most one per period)."""

    def __init__(self, log_period_s: float = 5.0, clock=time.monotonic):
        self.counts: dict[str, int] = {}
        self.accepted = 0
        self._last_log: dict[str, float] = {}
        self._period = log_period_s
        self._clock = clock

    def ok(self) -> None:
        self.accepted += 1

    def drop(self, cause: str) -> bool:
        """Count one drop; True when the caller should log it now (first time, then once per period)."""
        return self.add(cause, 1)

    def add(self, cause: str, n: int) -> bool:
        """Count n drops of one cause at once (a compiled node's counts, ctr_common.rt.DropBridge); True when the
        caller should log it now (first time, then once per period)."""
        self.counts[cause] = self.counts.get(cause, 0) + int(n)
        t = self._clock()
        last = self._last_log.get(cause)
        if last is None or t - last >= self._period:
            self._last_log[cause] = t
            return True
        return False

    @property
    def dropped(self) -> int:
        return sum(self.counts.values())

    def as_dict(self, prefix: str = "") -> dict[str, str]:
        d = {f"{prefix}accepted": str(self.accepted), f"{prefix}dropped": str(self.dropped)}
        d.update({f"{prefix}dropped_{k}": str(v) for k, v in sorted(self.counts.items())})
        return d


def load_yaml(path):
    """The document of a YAML file; ValueError naming the file for malformed YAML (OSError if unreadable)."""
    import yaml

    try:
        with open(path, "r", encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from None
