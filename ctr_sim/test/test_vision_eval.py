"""CI version of the vision evaluation (ctr_sim.vision_eval): 150 random frames with the default defects for
each of two seeds, asserted against the acceptance bounds of issue 5 (the 500-frame figures are in the report
and come from ``python -m ctr_sim.vision_eval --frames 500 --seed N``)."""

import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision"):  # pytest importlib-mode placeholders shadow the real packages
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)

from ctr_sim.vision_eval import main, run_evaluation  # noqa: E402


@pytest.mark.parametrize("seed", [1, 3])
def test_evaluation_acceptance(seed):
    st = run_evaluation(frames=150, seed=seed, progress=False)
    assert st["visible"] > 110 and st["absent"] > 0
    assert st["valid_visible"] == st["visible"]
    assert st["visible_invalid"] == 0, st["invalid_reasons"]   # no frame with a fully visible wire invalid
    assert st["not_visible_valid"] == 0                         # every frame without a (whole) visible wire invalid
    assert st["tip_angle_rms_deg"] <= 0.3
    assert st["tip_angle_p99_deg"] <= 1.0
    assert st["tip_position_rms_px"] <= 1.0
    assert st["exit_angle_rms_deg"] <= 0.5
    assert np.isfinite(st["segment_time_median_ms"])


def test_main_runs_and_writes_json(tmp_path, capsys):
    out = tmp_path / "ev.json"
    assert main(["--frames", "6", "--seed", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tip_angle_rms_deg" in text and out.exists()
