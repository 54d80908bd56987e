"""A Monte Carlo of whole scripted procedures in the closed-loop harness, on the independent world.

    python -m ctr_sim.montecarlo --scenes N --seed S [--scene K] [--fast-vision] [--out FILE]

Each scene k draws its parameters from numpy.random.default_rng([S, k]) (so scene k is the same whether it runs in
a batch or alone with ``--scene K``), writes them as an overlay of scene_rod.yaml (and of driver.yaml and
microscope.yaml where they change), and plays the demo's script (demo_joystick.yaml, the operator's vessel line
redrawn on the drawn vessel through the harness's camera) with the demo's watching operator
(ctr_sim.closed_loop.run_procedure): the shipped vision (rendered images and the real segmenter; ``--fast-vision``:
the synthetic observation), force and controller pipelines.  Draws (DRAWS, SI units):

    vessel angle           20-40 deg (the channel along the tissue surface; the surface turned with it)
    tissue stiffness       contact_stiffness x U(0.7, 1.3)
    puncture force         force_threshold x U(0.7, 1.3)
    backlash               0.1-0.3 mm on the stage axes; the controller is told it as a lab calibrates its stage,
                           within +-10 um (backlash_calibration_error_m; the shipped controller.yaml's 0.2 mm is
                           the seed's worst case, and a take-up sized for 0.2 mm on a 0.1 or 0.3 mm stage moves
                           the tip by the difference at each reversal)
    exit-angle bias        the bore's diametral clearance 20-80 um (the inner pair leans on the bore's wall)
    friction               surface mu 0.1-0.5, hole 0.05-0.4, the channel's v_f x U(0.7, 1.3)
    the wire               EI off by +-5 %, precurvature +-5 1/m
    image defects          sensor noise 1-4 grey levels, defocus 0.5-1.2 px, contrast 0.8-1.0, 0-6 lens stains,
                           radial lens distortion k1 -0.03-0.03, motion blur over 0-50 % of the frame interval
                           (ctr_sim.render.ImageDefects; with --fast-vision no image is rendered and they play no part)

Per scene: success (the stent delivered at its target depth, no fault), mode I drift (ClosedLoopLog.
orient_tip_drift, as the demo's summary: the true tip's largest displacement in ORIENT from where it was when ORIENT
began [m]; split by ClosedLoopLog.orient_pivot into the swing a straight unloaded wire turning about the hole must
give its tip, L_in 2 sin(turn / 2), and the pivot error left by control), mode II lateral error (the true
tip's largest distance from the x_T line through its reference over the first ADVANCE stretch [m]), the largest
true contact load after the puncture [N] outside the puncture itself (ORIENT and ADVANCE ticks while punctured),
and the stent's depth [m].  The last stdout line is a JSON summary: the success rate, the distribution (median,
p95, worst) of each figure with the worst scene's index and parameters, and the failed scenes; progress goes to
stderr.  Not in CI except for a 3-scene smoke test (tests/test_montecarlo.py).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from ctr_common.config import config_file
from ctr_control.modes import Mode

# name -> (low, high) of a uniform draw; "x" marks a factor on scene_rod.yaml's value
DRAWS = {
    "vessel_angle_deg": (20.0, 40.0),
    "contact_stiffness_x": (0.7, 1.3),
    "puncture_force_x": (0.7, 1.3),
    "backlash_m": (0.1e-3, 0.3e-3),
    "bore_clearance_m": (20e-6, 80e-6),
    "surface_friction": (0.1, 0.5),
    "hole_friction": (0.05, 0.4),
    "vessel_friction_x": (0.7, 1.3),
    "stiffness_error": (-0.05, 0.05),
    "precurvature_per_m": (-5.0, 5.0),
    "noise_std": (1.0, 4.0),
    "blur_sigma_px": (0.5, 1.2),
    "contrast": (0.8, 1.0),
    "stain_count": (0, 6),
    "distortion_k1": (-0.03, 0.03),
    "motion_blur": (0.0, 0.5),
    "backlash_calibration_error_m": (-10e-6, 10e-6),   # drawn last: the draws above are those of earlier batches
}
OPERATOR_STEP = "operator_marks_vessel"   # demo_joystick.yaml's step that draws the vessel line
LINE_LENGTH = 5e-3                        # [m] of the operator's line along the vessel from its entry


def draw(seed: int, scene: int) -> dict:
    """Scene ``scene``'s parameters (DRAWS) from default_rng([seed, scene]): the same for a scene alone or in a
    batch."""
    rng = np.random.default_rng([int(seed), int(scene)])
    out = {}
    for name, (lo, hi) in DRAWS.items():
        out[name] = int(rng.integers(lo, hi + 1)) if isinstance(lo, int) else float(rng.uniform(lo, hi))
    return out


def scene_files(params: dict, folder: Path) -> dict:
    """The overlays of one scene in ``folder``: {"scene": scene YAML, "driver": driver YAML, "microscope":
    microscope YAML, "script": joystick script} (paths)."""
    base = config_file("ctr_sim", "scene_rod.yaml")
    from ctr_sim.world import scene_document

    doc = scene_document(base)
    a = math.radians(params["vessel_angle_deg"])
    direction, normal = [math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0]
    rod = dict(doc.get("rod") or {})
    rod.update(contact_stiffness=float(rod.get("contact_stiffness", 2e4)) * params["contact_stiffness_x"],
               hole_friction=params["hole_friction"], stiffness_error=params["stiffness_error"],
               precurvature=params["precurvature_per_m"])
    pair = float(doc["bore"]["inner_pair_diameter"])
    over = dict(base=str(Path(base).resolve()), rod=rod,
                surface=dict(normal=normal, friction=params["surface_friction"]),
                vessel=dict(direction=direction,
                            friction_coefficient=float(doc["vessel"]["friction_coefficient"])
                            * params["vessel_friction_x"]),
                puncture=dict(force_threshold=float(doc["puncture"]["force_threshold"]) * params["puncture_force_x"]),
                bore=dict(inner_diameter=pair + params["bore_clearance_m"]))
    files = {"scene": folder / "scene.yaml", "driver": folder / "driver.yaml",
             "microscope": folder / "microscope.yaml", "script": folder / "script.yaml"}
    files["scene"].write_text(yaml.safe_dump(over), encoding="utf-8")
    drv = yaml.safe_load(Path(config_file("ctr_sim", "driver.yaml")).read_text(encoding="utf-8"))
    drv["axes"]["stage_default"]["backlash"] = params["backlash_m"]
    files["driver"].write_text(yaml.safe_dump(drv), encoding="utf-8")
    mic = yaml.safe_load(Path(config_file("ctr_sim", "microscope.yaml")).read_text(encoding="utf-8"))
    mic.setdefault("defects", {}).update(noise_std=params["noise_std"], blur_sigma_px=params["blur_sigma_px"],
                                         contrast=params["contrast"], stain_count=params["stain_count"],
                                         distortion_k1=params["distortion_k1"], motion_blur=params["motion_blur"])
    files["microscope"].write_text(yaml.safe_dump(mic), encoding="utf-8")
    return {k: str(v) for k, v in files.items()}


def _script_with_line(files: dict, calibration, entry, direction) -> None:
    """demo_joystick.yaml with the operator's vessel line redrawn on the scene's vessel (whole pixels, as by
    hand), written to files["script"]."""
    from ctr_sim.closed_loop import DEMO_JOYSTICK_YAML

    doc = yaml.safe_load(Path(DEMO_JOYSTICK_YAML).read_text(encoding="utf-8"))
    pts = calibration.to_pixel(np.array([entry, entry + LINE_LENGTH * np.asarray(direction)]))
    line = [[int(round(u)), int(round(v))] for u, v in pts]
    steps = [s for s in doc["segments"] if s.get("name") == OPERATOR_STEP]
    if len(steps) != 1:
        raise ValueError(f"{DEMO_JOYSTICK_YAML}: expected one {OPERATOR_STEP!r} step, found {len(steps)}")
    steps[0]["operator"]["vessel_line_px"] = line
    Path(files["script"]).write_text(yaml.safe_dump(doc), encoding="utf-8")


def figures(cl, log) -> dict:
    """One procedure's figures (module docstring), SI units."""
    xt = cl.scene.vessel_direction
    stretch = log.first_advance_stretch(xt)
    lateral = log.advance_lateral_error(np.array([xt[0], xt[1], 0.0]), mask=stretch) if stretch.any() else math.nan
    after = log.punctured & ((log.mode == Mode.ORIENT) | (log.mode == Mode.ADVANCE))
    load = float(np.max(np.hypot(*log.force_true[after].T))) if np.any(after) else math.nan
    events = [text for _, text in log.events]
    holds = [text for _, text in log.reasons if text]
    pivot = log.orient_pivot()
    return dict(success=bool(cl.world.stent_delivered and not log.fault), fault=log.fault,
                punctured=bool(np.any(log.punctured)), modes=[Mode(m).name for m in log.mode_order()],
                last_event=events[-1] if events else "", last_hold=holds[-1] if holds else "",
                orient_drift_m=float(log.orient_tip_drift()), orient_inserted_m=pivot["inserted"],
                orient_turn_rad=pivot["turn"], orient_swing_m=pivot["swing"], orient_pivot_error_m=pivot["pivot_error"],
                advance_lateral_m=float(lateral),
                contact_load_max_n=load, stent_depth_m=float(cl.world.stent_depth), duration_s=float(log.t[-1]))


def calibrated_backlash(params: dict):
    """The controller's backlash model (ctr_control.backlash.BacklashParams from controller.yaml) with the dead band
    [m] a calibration of the scene's stage finds: its drawn backlash plus the calibration's error, on x, y, z."""
    import dataclasses

    from ctr_control.core import CoreParams
    from ctr_sim.closed_loop import CONTROLLER_YAML

    width = max(0.0, params["backlash_m"] + params["backlash_calibration_error_m"])
    return dataclasses.replace(CoreParams.from_yaml(CONTROLLER_YAML).backlash, widths=(width,) * 3)


def run_scene(seed: int, k: int, fast_vision: bool = False) -> dict:
    """Scene k of seed's Monte Carlo through the harness: {"scene": k, "params": ..., figures...}."""
    from ctr_sim.closed_loop import procedure_loop, run_procedure
    from ctr_sim.world import Scene

    params = draw(seed, k)
    with tempfile.TemporaryDirectory(prefix=f"ctr_mc_{k}_") as tmp:
        files = scene_files(params, Path(tmp))
        camera = procedure_loop(files["scene"], microscope_yaml=files["microscope"], fast_vision=True).calibration_w
        sc = Scene.from_yaml(files["scene"])
        _script_with_line(files, camera, sc.vessel_entry, sc.vessel_direction)
        cl, log = run_procedure(files["script"], files["scene"], driver_yaml=files["driver"],
                                microscope_yaml=files["microscope"], fast_vision=fast_vision, seed=k,
                                controller_overrides=dict(backlash=calibrated_backlash(params)))
    out = dict(scene=int(k), params=params)
    out.update(figures(cl, log))
    return out


def _distribution(values) -> dict:
    v = np.asarray([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        return dict(median=None, p95=None, worst=None, n=0)
    return dict(median=float(np.median(v)), p95=float(np.percentile(v, 95)), worst=float(np.max(v)), n=int(v.size))


def summarise(results: list, seed: int) -> dict:
    """The batch's summary: success rate, each figure's distribution with its worst scene, the failures."""
    out = dict(seed=int(seed), scenes=len(results),
               success_rate=float(np.mean([r["success"] for r in results])) if results else math.nan,
               failed=[dict(scene=r["scene"], fault=r["fault"], punctured=r["punctured"], modes=r["modes"],
                            last_event=r["last_event"], last_hold=r["last_hold"], params=r["params"])
                       for r in results if not r["success"]])
    for key in ("orient_drift_m", "orient_swing_m", "orient_pivot_error_m", "orient_inserted_m", "advance_lateral_m",
                "contact_load_max_n", "stent_depth_m"):
        dist = _distribution(r[key] for r in results)
        finite = [r for r in results if math.isfinite(r[key])]
        if finite:
            worst = max(finite, key=lambda r: r[key])
            dist.update(worst_scene=worst["scene"], worst_params=worst["params"])
        out[key] = dist
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description="Monte Carlo of whole procedures on the independent world")
    ap.add_argument("--scenes", type=int, default=10, help="number of scenes (0 .. N-1)")
    ap.add_argument("--seed", type=int, default=0, help="the batch's seed")
    ap.add_argument("--scene", type=int, default=None, help="run scene K alone (its JSON on the last line)")
    ap.add_argument("--fast-vision", action="store_true", help="synthetic observations instead of rendering")
    ap.add_argument("--out", default=None, help="also write every scene's result, one JSON line each as it ends, and "
                                                "the summary as the last line, to this file")
    a = ap.parse_args(argv)
    if a.scenes < 1 or (a.scene is not None and a.scene < 0):
        ap.error("--scenes must be >= 1 and --scene >= 0")
    ks = [a.scene] if a.scene is not None else list(range(a.scenes))
    results, t0 = [], time.monotonic()
    sink = open(a.out, "w", encoding="utf-8") if a.out else None   # noqa: SIM115 (lines flushed as scenes end)
    for i, k in enumerate(ks):
        r = run_scene(a.seed, k, a.fast_vision)
        results.append(r)
        if sink:
            sink.write(json.dumps(r) + "\n")
            sink.flush()
        print(f"[montecarlo {time.monotonic() - t0:7.1f} s] scene {k} ({i + 1}/{len(ks)}): "
              f"{'delivered' if r['success'] else 'FAILED ' + r['fault']}, drift {r['orient_drift_m'] * 1e6:.1f} um "
              f"(swing {r['orient_swing_m'] * 1e6:.1f}, pivot error {r['orient_pivot_error_m'] * 1e6:.1f}), "
              f"lateral {r['advance_lateral_m'] * 1e6:.1f} um, load {r['contact_load_max_n'] * 1e3:.2f} mN, "
              f"vessel {r['params']['vessel_angle_deg']:.1f} deg", file=sys.stderr, flush=True)
    out = results[0] if a.scene is not None else summarise(results, a.seed)
    if sink:
        sink.write(json.dumps(dict(summary=out)) + "\n")
        sink.close()
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
