"""Tests of ctr_control.backlash: the play operator against hand-computed values, the take-up profile against
its bounds and the kinematics of the dead band."""
import math

import numpy as np
import pytest

from ctr_control.backlash import BacklashModel, BacklashParams

H = 0.2e-3          # total dead band [m]
DT = 1e-3


def test_play_operator_closed_form():
    """Centred start; motor 0 -> +1 mm -> +0.5 mm -> +1 mm: carriage = m - h/2 on the way up (once engaged),
    stays at 0.9 mm until the motor is h below, then m + h/2; and back up after h of travel again."""
    b = BacklashModel(BacklashParams(widths=(H, 0.0, H)))
    b.update([0.0, 0.0, 0.0])
    path = np.concatenate([np.linspace(0, 1e-3, 101), np.linspace(1e-3, 0.5e-3, 51)[1:],
                           np.linspace(0.5e-3, 1e-3, 51)[1:]])
    for m in path:
        c = b.update([m, m, -m])
    # at the end the motor went 0.5 -> 1.0 mm: engaged upwards again, c = m - h/2 (mirrored on z)
    assert c[0] == pytest.approx(1e-3 - H / 2, abs=1e-15)
    assert c[1] == pytest.approx(1e-3, abs=1e-15)             # width 0: carriage = motor
    assert c[2] == pytest.approx(-1e-3 + H / 2, abs=1e-15)
    b2 = BacklashModel(BacklashParams(widths=(H, H, H)))
    b2.update([0.0, 0.0, 0.0])
    for m in np.linspace(0, 1e-3, 101):
        b2.update([m, 0.0, 0.0])
    assert b2.carriage[0] == pytest.approx(0.9e-3, abs=1e-15)
    for m, expect in ((0.85e-3, 0.9e-3), (0.8e-3, 0.9e-3), (0.7e-3, 0.8e-3), (0.5e-3, 0.6e-3)):
        b2.update([m, 0.0, 0.0])
        assert b2.carriage[0] == pytest.approx(expect, abs=1e-15)
    assert b2.remaining(0, -1) == pytest.approx(0.0, abs=1e-15)     # engaged downwards
    assert b2.remaining(0, +1) == pytest.approx(H, abs=1e-15)        # the whole band to go up


def run_takeup(v_law, params, start_engaged=-1, max_ticks=2000):
    """Integrate a motor (exactly, q += v dt) under plan() until the take-up ends; returns the log."""
    b = BacklashModel(params)
    b.reset([0.0, 0.0, 0.0], engaged=(start_engaged, 0, 0))
    m = [0.0, 0.0, 0.0]
    speeds, carriages, ticks = [], [], 0
    while ticks < max_ticks:
        b.update(m)
        out, takeup = b.plan(v_law, DT)
        if not takeup:
            return out, speeds, carriages, ticks, b
        speeds.append(out[0])
        carriages.append(b.carriage[0])
        m = [m[k] + out[k] * DT for k in range(3)]
        ticks += 1
    raise AssertionError("take-up did not finish")


def test_takeup_profile_crosses_the_band_within_bounds():
    p = BacklashParams(widths=(H, H, H))
    out, speeds, carriages, ticks, b = run_takeup([1e-4, 0.0, 0.0], p)
    s = np.array(speeds)
    assert np.all(s > 0) and s.max() <= p.takeup_speed + 1e-15
    acc = np.abs(np.diff(np.concatenate([[0.0], s]))) / DT
    assert acc.max() <= p.takeup_acceleration * (1 + 1e-9) + 1e-12
    assert np.ptp(carriages) == 0.0                       # the carriage never moved during the take-up
    assert sum(s) * DT == pytest.approx(H, abs=p.tolerance)   # the motor crossed the whole band
    # a trapezoid (speed and acceleration bounded) needs at least this long:
    t_min = H / p.takeup_speed + p.takeup_speed / p.takeup_acceleration
    assert ticks * DT >= 0.95 * t_min                  # (Euler steps start at a dt, not 0)
    assert ticks * DT <= 1.5 * t_min
    assert out == [1e-4, 0.0, 0.0]                        # engaged: the law's command passes


def test_small_reversal_demand_holds_the_axis():
    p = BacklashParams(widths=(H, H, H))
    b = BacklashModel(p)
    b.reset([0.0, 0.0, 0.0], engaged=(-1, 1, 0))
    out, takeup = b.plan([0.5 * p.reverse_speed, 1e-4, 0.0], DT)
    assert not takeup and out == [0.0, 1e-4, 0.0]        # x: tiny opposite demand -> 0; y: engaged -> pass
    out, takeup = b.plan([2 * p.reverse_speed, 1e-4, 0.0], DT)
    assert takeup and out[1] == 0.0 and out[0] > 0        # x must reverse: y held during the take-up


def test_disabled_axis_and_bad_params():
    b = BacklashModel(BacklashParams(widths=(0.0, 0.0, 0.0)))
    assert not b.enabled
    b.update([1.0, 2.0, 3.0])
    assert b.plan([-1e-3, 1e-3, 0.0], DT) == ([-1e-3, 1e-3, 0.0], False)
    with pytest.raises(ValueError, match="widths"):
        BacklashParams(widths=(H, -1.0, H))
    with pytest.raises(ValueError, match="widths"):
        BacklashParams(widths=(H, math.nan, H))
    with pytest.raises(ValueError, match="takeup_speed"):
        BacklashParams(takeup_speed=0.0)
