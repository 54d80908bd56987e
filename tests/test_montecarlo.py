"""ctr_sim.montecarlo: the 3-scene smoke test of the Monte Carlo of whole procedures (issue 22; the 100-scene run is
not in CI).  A scene's draws land in the files the harness runs, a scene replayed alone gives the same result, and
the summary is the statistics of the scenes' figures."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ctr_sim import montecarlo
from ctr_sim.world import Scene

SEED = 7
# three whole procedures in a process (about 200 s on a slowed 2-core VM): more than pytest.ini's 300 s default
pytestmark = pytest.mark.timeout(900)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """(summary, the 3 scenes' results, scene 2 replayed alone): the batch and the replay run side by side, each
    its own process (the replay gets nothing from the batch but the seed and the scene's index)."""
    out = tmp_path_factory.mktemp("mc") / "mc.json"
    cmd = [sys.executable, "-m", "ctr_sim.montecarlo", "--seed", str(SEED), "--fast-vision"]
    runs = [subprocess.Popen(cmd + extra, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for extra in (["--scenes", "3", "--out", str(out)], ["--scenes", "3", "--scene", "2"])]
    done = [p.communicate(timeout=840) for p in runs]
    for p, (_, err) in zip(runs, done):
        assert p.returncode == 0, err[-3000:]
    assert done[0][1].count("[montecarlo") == 3                       # one progress line per scene
    summary = json.loads(done[0][0].strip().splitlines()[-1])
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert json.dumps(lines[-1]) == json.dumps(dict(summary=summary))   # the file ends with the printed summary
    return summary, lines[:-1], json.loads(done[1][0].strip().splitlines()[-1])


def test_draws_are_in_their_ranges_and_reach_the_scene_files(tmp_path):
    for k in range(20):
        p = montecarlo.draw(SEED, k)
        for name, (lo, hi) in montecarlo.DRAWS.items():
            assert lo <= p[name] <= hi, (name, p[name])
    assert montecarlo.draw(SEED, 3) == montecarlo.draw(SEED, 3) != montecarlo.draw(SEED + 1, 3)
    p = montecarlo.draw(SEED, 4)
    files = montecarlo.scene_files(p, tmp_path)
    sc = Scene.from_yaml(files["scene"])
    assert sc.model == "rod"
    assert math.degrees(math.atan2(sc.vessel_direction[1], sc.vessel_direction[0])) == pytest.approx(
        p["vessel_angle_deg"], abs=1e-9)
    assert abs(float(sc.vessel_direction @ sc.surface_normal)) < 1e-12     # the channel along the surface
    assert sc.bore_clearance == pytest.approx(p["bore_clearance_m"], abs=1e-12)
    assert sc.rod.hole_friction == p["hole_friction"] and sc.friction == p["surface_friction"]
    # the plant's backlash is the draw; the controller's is the draw as a calibration finds it (within 10 um)
    import yaml
    with open(files["driver"], encoding="utf-8") as fh:
        drv = yaml.safe_load(fh)
    assert drv["axes"]["stage_default"]["backlash"] == p["backlash_m"]
    widths = montecarlo.calibrated_backlash(p).widths
    assert len(widths) == 3 and all(abs(w - p["backlash_m"]) <= 10e-6 for w in widths)
    assert montecarlo.calibrated_backlash({**p, "backlash_m": 5e-6, "backlash_calibration_error_m": -8e-6}).widths \
        == (0.0, 0.0, 0.0)


def test_summary_is_the_statistics_of_the_scenes(batch):
    summary, results, _ = batch
    assert summary["scenes"] == 3 and [r["scene"] for r in results] == [0, 1, 2]
    assert summary["success_rate"] == pytest.approx(np.mean([r["success"] for r in results]))
    assert {f["scene"] for f in summary["failed"]} == {r["scene"] for r in results if not r["success"]}
    for key in ("orient_drift_m", "advance_lateral_m", "contact_load_max_n", "stent_depth_m"):
        vals = [r[key] for r in results if math.isfinite(r[key])]
        assert summary[key]["worst"] == pytest.approx(max(vals))
        assert summary[key]["median"] == pytest.approx(float(np.median(vals)))
        worst = results[summary[key]["worst_scene"]]
        assert worst[key] == pytest.approx(max(vals)) and summary[key]["worst_params"] == worst["params"]
    for r in results:
        assert r["duration_s"] > 10.0                                      # a whole procedure was played
        if r["success"]:
            assert 0.0 < r["stent_depth_m"] < 3e-3


def test_a_scene_replayed_alone_gives_the_same_result(batch):
    _, results, again = batch
    assert json.dumps(again) == json.dumps(results[2])     # NaN-safe, bit for bit (JSON floats round-trip)
