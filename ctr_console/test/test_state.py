"""ctr_console.state: the aggregate the page shows (force band, events, staleness, drops, tip path)."""
import math

import numpy as np
import pytest

from ctr_console.state import ConsoleState, event_kind, force_gauge


def test_force_band_is_the_estimate_plus_minus_1_96_sigma_along_the_force():
    f = np.array([3e-3, 4e-3])                      # |F| = 5 mN
    u = f / 5e-3
    cov = np.array([[4e-6, 0.0], [0.0, 1e-6]]) * 1e-0 * 1e-0
    sigma = math.sqrt(u @ cov @ u)                  # along the force
    g = force_gauge(True, f, cov.ravel(), "whole wire", 0.015)
    assert g["magnitude"] == pytest.approx(5e-3)
    assert g["band"][1] == pytest.approx(5e-3 + 1.96 * sigma, rel=1e-6)
    assert g["band"][0] == pytest.approx(max(0.0, 5e-3 - 1.96 * sigma), abs=1e-12)
    assert g["bound"] == pytest.approx(5e-3 + 1.645 * sigma, rel=1e-6)
    assert g["limit"] == 0.015
    bad = force_gauge(True, [math.nan, 0.0], [0, 0, 0, 0], "x", 0.015)
    assert not bad["valid"]
    assert force_gauge(False, [0, 0], [0, 0, 0, 0], "no contact", 0.05)["reason"] == "no contact"


def test_events_staleness_limits_and_drops():
    s = ConsoleState()
    assert any("nothing received" in x for x in s.stale(0.0))
    s.on_controller(1.0, 0, "", (0, 0, 0), (1e-3, 0, 0), 1000.0, 1.1e-3)
    s.on_controller(1.02, 1, "hold: force sensing lost", (0, 0, 0), (1e-3, 0, 0), 1000.0, 1.1e-3)
    s.on_controller(1.04, 1, "hold: force sensing lost", (0, 0, 0), (1e-3, 0, 0), 1000.0, 1.1e-3)   # no repeat
    s.on_controller(1.06, 1, "refused: ADVANCE needs a vessel direction x_T", (0, 0, 0), (1e-3, 0, 0), 1e3, 1e-3)
    s.on_controller(1.08, 3, "FAULT: estop", (0, 0, 0), (1e-3, 0, 0), 1e3, 1e-3)
    assert [e["kind"] for e in s.events] == ["hold", "refusal", "fault"]
    assert s.active_limit() == 0.015
    s.on_controller(1.1, 0, "", (0, 0, 0), (2e-3, 0, 0), 1e3, 1e-3)
    assert s.active_limit() == 0.05
    assert len(s.tip_path) == 2                   # 1 mm apart; the repeats at one place are one point
    s.on_joints(1.1, {"stage_x": 1e-4, "stage_y": math.nan, "stent_pusher": 2e-3})
    assert s.dropped == {"joints_non_finite": 1} and s.stage_xy() is None
    s.on_observation(1.1, True, (0, 0), (math.nan, 0), np.zeros((3, 2)), 0.1, False, math.nan)
    assert s.dropped["observation_non_finite"] == 1 and not s.observation
    s.on_force(1.1, True, (math.inf, 0.0), [1e-10, 0, 0, 1e-10], "whole wire")
    assert s.dropped["force_non_finite"] == 1 and not s.force
    for name in ("image", "force", "observation"):
        s.arrival[name] = 1.1
    snap = s.snapshot(1.2)
    assert snap["stale"] == []
    assert snap["stent_pusher"] == 2e-3 and snap["controller"]["mode_name"] == "IDLE"
    late = s.snapshot(2.0)["stale"]
    assert any(x.startswith("controller:") for x in late) and any(x.startswith("image:") for x in late)
    assert event_kind(3, "anything") == "fault"
