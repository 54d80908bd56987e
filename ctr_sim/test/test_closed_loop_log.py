"""ClosedLoopLog's mode I figures on synthetic logs whose answers are known in closed form (no harness run)."""
import dataclasses
import math

import numpy as np
import pytest

from ctr_control.modes import Mode
from ctr_sim.closed_loop import ClosedLoopLog


def _log(tip, tip_angle, hole, mode, punctured):
    n = len(tip)
    kw = {}
    for f in dataclasses.fields(ClosedLoopLog):
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            kw[f.name] = np.zeros((n, 6))
    kw.update(t=np.arange(n) * 1e-3, mode=np.asarray(mode), tip_world=np.asarray(tip, float),
              tip_angle=np.asarray(tip_angle, float), hole_world=np.asarray(hole, float),
              punctured=np.asarray(punctured, bool))
    return ClosedLoopLog(**kw)


H = np.array([1.0e-3, -0.4e-3])
L_IN = 95e-6
TURN = math.radians(30.0)


def _turning(slide=0.0):
    """IDLE for 10 ticks, then ORIENT for 300: the wire turns from 0 to TURN about H, its tip L_IN beyond H and
    ``slide`` [m] further along the wire by the end (linear in time)."""
    idle, n = 10, 300
    th = np.concatenate([np.zeros(idle), np.linspace(0.0, TURN, n)])
    length = L_IN + np.concatenate([np.zeros(idle), np.linspace(0.0, slide, n)])
    tip = H + length[:, None] * np.column_stack([np.cos(th), np.sin(th)])
    mode = np.array([int(Mode.IDLE)] * idle + [int(Mode.ORIENT)] * n)
    return _log(tip, th, np.tile(H, (idle + n, 1)), mode, np.ones(idle + n, bool))


def test_a_rigid_turn_about_the_hole_is_all_swing_and_no_pivot_error():
    log = _turning()
    p = log.orient_pivot()
    assert p["inserted"] == pytest.approx(L_IN, rel=1e-12)
    assert p["turn"] == pytest.approx(TURN, rel=1e-12)
    assert p["swing"] == pytest.approx(L_IN * 2 * math.sin(TURN / 2), rel=1e-12)
    assert p["pivot_error"] == pytest.approx(0.0, abs=1e-15)
    # the tip's drift of the demo summary is the swing's chord here: the largest displacement is at the end
    assert log.orient_tip_drift() == pytest.approx(p["swing"], rel=1e-9)


def test_a_wire_sliding_through_the_hole_is_pivot_error():
    p = _turning(slide=12e-6).orient_pivot()
    assert p["pivot_error"] == pytest.approx(12e-6, rel=1e-9)


def test_no_orient_through_a_hole_gives_nan():
    log = _turning()
    free = dataclasses.replace(log, punctured=np.zeros(len(log.t), bool))
    assert all(math.isnan(v) for v in free.orient_pivot().values())
