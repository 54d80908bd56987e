"""Helpers for interface tests: fill any rclpy message with non-default values, and flatten messages to plain
Python (rclpy and rosbags messages alike) so that they can be compared field by field."""
from __future__ import annotations

import importlib
import random
from pathlib import Path

import numpy as np

MSG_DIR = Path(__file__).resolve().parent.parent / "ctr_msgs"
CTR_MESSAGES = sorted(p.stem for p in (MSG_DIR / "msg").glob("*.msg"))


def rclpy_type(full: str):
    """'ctr_msgs/msg/TipForce' -> the rclpy class."""
    pkg, kind, name = full.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _value(t: str, rng: random.Random):
    base = t.split("<")[0]
    if base in ("double", "float"):
        return rng.uniform(-1e3, 1e3) if base == "double" else float(np.float32(rng.uniform(-10, 10)))
    if base == "boolean":
        return rng.random() < 0.5
    if base in ("uint8", "octet", "byte", "char"):
        return rng.randrange(0, 4)
    if base in ("int8", "int16", "int32", "int64"):
        return rng.randrange(-100, 100)
    if base in ("uint16", "uint32", "uint64"):
        return rng.randrange(0, 1000)
    if base == "string":
        return "".join(rng.choice("abcxyz_/") for _ in range(rng.randrange(1, 12)))
    raise KeyError(t)


def fill(msg, rng: random.Random):
    """Set every field of an rclpy message to a random, non-default value (recursively)."""
    for name, t in msg.get_fields_and_field_types().items():
        if t.startswith("sequence<") or "[" in t:
            inner = t[len("sequence<"):-1] if t.startswith("sequence<") else t.split("[")[0]
            n = int(t.split("[")[1][:-1]) if ("[" in t and not t.endswith("[]")) else rng.randrange(1, 6)
            if "/" in inner:
                vals = [fill(rclpy_type(inner.replace("/", "/msg/", 1)) (), rng) for _ in range(n)]
            else:
                vals = [_value(inner, rng) for _ in range(n)]
            setattr(msg, name, vals)
        elif "/" in t:
            fill(getattr(msg, name), rng)
        elif name == "nanosec":
            msg.nanosec = rng.randrange(0, 10 ** 9)
        else:
            setattr(msg, name, _value(t, rng))
    return msg


def plain(m):
    """A message (rclpy or rosbags) as nested dicts/lists of Python scalars."""
    if hasattr(m, "get_fields_and_field_types"):
        return {k: plain(getattr(m, k)) for k in m.get_fields_and_field_types()}
    if hasattr(m, "__dataclass_fields__"):
        import dataclasses  # fields() leaves out the ClassVar constants (e.g. MODE_IDLE) rosbags declares

        return {f.name: plain(getattr(m, f.name)) for f in dataclasses.fields(m)
                if f.name != "__msgtype__" and not f.name.isupper()}
    if isinstance(m, (list, tuple, np.ndarray)) or type(m).__name__ == "array":
        return [plain(x) for x in m]
    if isinstance(m, (np.generic,)):
        return m.item()
    if isinstance(m, bytes):
        return list(m)
    return m
