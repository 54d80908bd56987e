"""The demo's report: metrics (summary.json), figures (PNG) and report.md from a recorded run's bag.

Pure analysis (no rclpy): reads the bag with ctr_common.bag (rosbags), aligns topics by their header stamps and
computes what docs/architecture.md "Commands" lists for summary.json. Frames: the ground-truth tip is in frame O, which
sits at the TRUE stage position (sim/true_js); world positions are true stage + tip. Vision's observation is in
frame O placed at the ENCODER stage position (measured_js), so its world tip is encoder stage + observed tip.

    python -m ctr_sim.report runs/<timestamp>      # (re)writes report.md, summary.json and the figures
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctr_common.contract import STAGE_JOINTS, Mode, mode_name
from ctr_force.pipeline import BAND_Z

STAGE = STAGE_JOINTS


def _t(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


@dataclass
class Series:
    """One topic's values as arrays, by header stamp [s]."""

    t: np.ndarray
    v: dict[str, np.ndarray] = field(default_factory=dict)

    def at(self, key: str, t) -> np.ndarray:
        """Linear interpolation of a column at times t (held constant outside the recorded span)."""
        col = self.v[key]
        if col.ndim == 1:
            return np.interp(t, self.t, col)
        return np.stack([np.interp(t, self.t, col[:, k]) for k in range(col.shape[1])], axis=-1)


@dataclass
class RunData:
    gt: Series | None = None
    true_js: Series | None = None
    enc_js: Series | None = None
    obs: Series | None = None
    force: Series | None = None
    state: Series | None = None
    servo_t: np.ndarray | None = None
    servo_feed: np.ndarray | None = None  # (n, 2) servo_jv guide_wire, stent_pusher velocity [m/s] at servo_t
    force_arrival: np.ndarray | None = None  # bag receive time [s] of each force estimate (force's order)
    diag: dict[str, dict[str, str]] = field(default_factory=dict)  # last key/values per status name
    frames: list = field(default_factory=list)  # (t, image array) samples
    topics: dict[str, int] = field(default_factory=dict)


def _stack(rows: list[dict]) -> Series:
    t = np.array([r.pop("t") for r in rows])
    order = np.argsort(t, kind="stable")
    keys = rows[0].keys() if rows else []
    return Series(t[order], {k: np.asarray([r[k] for r in rows])[order] for k in keys})


# the perception chain's topics (their stamps are the image's) -> latency_chain's names
LATENCY_TOPICS = {"/microscope/image_raw": "image", "/guidewire/observation": "observation",
                  "/force/estimate": "force"}


def load_run(bag_path, frame_times=None) -> RunData:
    """Read a demo bag into arrays. frame_times: stamps [s] near which to keep microscope frames."""
    from ctr_common.bag import decode_messages, info

    run = RunData()
    run.topics = {t: n for t, (_, n) in info(bag_path).topics.items()}
    rows: dict[str, list] = {k: [] for k in ("gt", "true", "enc", "obs", "force", "state")}
    servo = []
    images = []
    latency = {"image": [], "observation": [], "force": []}   # bag receive time - header stamp [s]
    wanted = {"/sim/ground_truth", "/sim/true_js", "/measured_js", "/guidewire/observation", "/force/estimate",
              "/controller/state", "/servo_jv", "/diagnostics", "/microscope/image_raw"}
    last_img_t = -1e9
    for topic, _t_ns, m in decode_messages(bag_path, wanted & set(run.topics)):
        if topic in LATENCY_TOPICS:
            latency[LATENCY_TOPICS[topic]].append(_t_ns * 1e-9 - _t(m.header))
        if topic == "/sim/ground_truth":
            rows["gt"].append(dict(t=_t(m.header), tip=[m.tip.x, m.tip.y], exit=[m.exit.x, m.exit.y],
                                   tip_angle=m.tip_angle, exit_angle=m.exit_angle,
                                   force=[m.tip_force.x, m.tip_force.y], in_contact=m.in_contact,
                                   punctured=m.punctured, stent=m.stent_position))
        elif topic in ("/sim/true_js", "/measured_js"):
            pos = dict(zip(m.name, m.position))
            if all(k in pos for k in STAGE):
                row = dict(t=_t(m.header), stage=[pos[k] for k in STAGE],
                           joints=[pos.get(k, np.nan) for k in ("angle_tube", "stent_pusher", "guide_wire")])
                if topic == "/measured_js":   # the guide wire's velocity [m/s] and drive force [N] (nan: absent)
                    n = len(m.name)
                    gw = list(m.name).index("guide_wire") if "guide_wire" in m.name else -1
                    ok = gw >= 0 and len(m.velocity) == n and len(m.effort) == n
                    row.update(feed_v=m.velocity[gw] if ok else np.nan, feed_u=m.effort[gw] if ok else np.nan)
                rows["true" if topic == "/sim/true_js" else "enc"].append(row)
        elif topic == "/guidewire/observation":
            rows["obs"].append(dict(t=_t(m.header), valid=m.valid, tip=[m.tip.x, m.tip.y],
                                    tip_angle=m.tip_angle, exit_angle=m.exit_angle, confidence=m.confidence))
        elif topic == "/force/estimate":
            rows["force"].append(dict(t=_t(m.header), valid=m.valid, magnitude=m.magnitude,
                                      force=[m.force.x, m.force.y], cov=list(m.covariance), arrival=_t_ns * 1e-9))
        elif topic == "/controller/state":
            rows["state"].append(dict(t=_t(m.header), mode=m.mode, rate=m.loop_rate, p99=m.loop_period_p99,
                                      ref=[m.tip_reference.x, m.tip_reference.y],
                                      est=[m.tip_estimate.x, m.tip_estimate.y], fault=m.fault))
        elif topic == "/servo_jv":
            vel = dict(zip(m.name, m.velocity))
            servo.append((_t(m.header), vel.get("guide_wire", np.nan), vel.get("stent_pusher", np.nan)))
        elif topic == "/diagnostics":
            for st in m.status:
                run.diag[st.name] = {kv.key: kv.value for kv in st.values} | {"_message": st.message}
        elif topic == "/microscope/image_raw":
            t = _t(m.header)
            if frame_times is not None and any(abs(t - ft) < 0.06 for ft in frame_times) and t - last_img_t > 0.5:
                img = np.frombuffer(bytes(m.data), np.uint8).reshape(m.height, m.step)[:, : m.width]
                images.append((t, img.copy()))
                last_img_t = t
    names = {"gt": "gt", "true": "true_js", "enc": "enc_js", "obs": "obs", "force": "force", "state": "state"}
    for k, attr in names.items():
        if rows[k]:
            setattr(run, attr, _stack(rows[k]))
    if servo:
        sv = np.array(servo)
        sv = sv[np.argsort(sv[:, 0], kind="stable")]
        run.servo_t, run.servo_feed = sv[:, 0], sv[:, 1:]
    if run.force is not None:
        run.force_arrival = run.force.v.pop("arrival")
    run.frames = images
    run.latency = {k: np.asarray(v) for k, v in latency.items()}
    return run


def latency_chain(run: RunData) -> dict:
    """The perception latency chain [s], p50 and p95 of each link from the image's stamp: its arrival at the
    recorder (image), the observation's and the force estimate's arrival (their stamps are the image's), and the
    first control tick that used the observation / the force estimate (the controller's diagnostics)."""
    out = {}
    for key, lat in getattr(run, "latency", {}).items():
        if lat.size:
            out[f"image_to_{key}_arrival" if key != "image" else "image_arrival"] = {
                "p50": round(float(np.percentile(lat, 50)), 5), "p95": round(float(np.percentile(lat, 95)), 5)}
    ctl = next((v for k, v in run.diag.items() if "controller" in k), {})
    for key in ("observation", "force"):
        if f"latency.{key}_to_tick_p95_s" in ctl:
            out[f"image_to_{key}_used_by_tick"] = {"p50": float(ctl[f"latency.{key}_to_tick_p50_s"]),
                                                  "p95": float(ctl[f"latency.{key}_to_tick_p95_s"])}
    return out


def mode_intervals(state: Series) -> list[tuple[int, float, float]]:
    """(mode, t_start, t_end) runs of the controller's mode."""
    out = []
    modes = state.v["mode"]
    start = 0
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            out.append((int(modes[start]), float(state.t[start]), float(state.t[i - 1])))
            start = i
    return out


def supervisor_reasons(state: Series, gap_s: float = 0.1) -> list[tuple[str, float, float]]:
    """What held, refused or shaped the motion, from controller/state's ``fault`` field (the FAULT reason, else
    the latest refusal and the rules that acted, "; "-joined): (reason, total time [s], first time [s]) per
    reason, the reason being the text before its first ':' (numbers differ between messages), longest total
    first.  Each state message counts until the next one, at most gap_s [s] (a gap in the stream is not time in
    the reason)."""
    if state is None or state.t.size == 0:
        return []
    dt = np.minimum(np.diff(state.t, append=state.t[-1]), gap_s)
    total: dict[str, float] = {}
    first: dict[str, float] = {}
    for t, d, text in zip(state.t, dt, state.v["fault"]):
        for part in str(text).split("; "):
            key = part.split(":")[0].strip()
            if key:
                total[key] = total.get(key, 0.0) + float(d)
                first.setdefault(key, float(t))
    return sorted(((k, total[k], first[k]) for k in total), key=lambda r: -r[1])


def fresh_ground_truth(gt: Series) -> np.ndarray:
    """Mask of the ground-truth samples that are not an exact repeat of the previous one (tip and exit A in
    frame O).  The microscope node stamps each world update with its clock; when sim/true_js reaches it late it
    updates the world from the same joints again and publishes the same state with a newer stamp (repeats can
    last a hundred milliseconds while the stage moves tens of micrometres), which paired with the true stage at
    that newer stamp would count as tip drift.  A robot at rest repeats its state too; leaving those samples out
    changes no displacement."""
    key = np.hstack([gt.v["tip"], gt.v["exit"]])
    out = np.ones(len(gt.t), bool)
    out[1:] = np.any(key[1:] != key[:-1], axis=1)
    return out


def world_tip(run: RunData, t) -> np.ndarray:
    """Ground-truth tip in the world frame [m] at times t: true stage (x, y) + tip in frame O."""
    return run.true_js.at("stage", t)[..., :2] + run.gt.at("tip", t)


# The topics of docs/architecture.md's table that stream during the procedure (estop publishes on change only, and
# controller/set_mode is a service): a demo bag must hold messages of each (the images unless left out)
DESIGN_STREAM_TOPICS = ("/microscope/image_raw", "/guidewire/observation", "/guidewire/overlay", "/measured_js",
                        "/servo_jv", "/measured_cp", "/kinematics/jacobian", "/measured_cf", "/force/estimate",
                        "/joy", "/operator/command", "/controller/state", "/diagnostics")


def empty_design_topics(bag_path, images: bool = True) -> list[str]:
    """DESIGN_STREAM_TOPICS that the bag at ``bag_path`` holds no message of (``images`` False: the two image
    topics are not asked for)."""
    from ctr_common import bag

    topics = bag.info(Path(bag_path)).topics
    want = [t for t in DESIGN_STREAM_TOPICS if images or t not in ("/microscope/image_raw", "/guidewire/overlay")]
    return [t for t in want if topics.get(t, ("", 0))[1] == 0]


# The shortest straight end [m] whose direction vision can be asked for to 0.3 deg: a line fitted over L_px pixels
# of centreline with 0.25 px noise per pixel has an angle std of 0.25 sqrt(12) / L_px^1.5 rad, 0.0052 rad (0.3 deg)
# at L_px = 30, i.e. 0.6 mm at 20 um/px (microscope.yaml).  A tip just through the vessel wall ends in a straight
# piece along x_T shorter than that, behind a kink at the hole: its direction is ground truth's tip angle but no
# image resolves it (vision reports the tangent of the wire it sees, a blend across the kink).
TIP_OBSERVABLE_LENGTH = 0.6e-3


def inserted_length(run: RunData, vessel_direction) -> np.ndarray:
    """The wire's length l_in [m] beyond the hole at each ground-truth sample (nan when not punctured or without
    x_T).  ctr_sim.world puts the tip at H + l_in x_T with l_in = 0 at the puncture and H fixed in the world, so
    l_in = (B_W - B_W(first punctured sample)) . x_T within each punctured interval."""
    gt = run.gt
    out = np.full(gt.t.shape, np.nan)
    if vessel_direction is None or run.true_js is None:
        return out
    u = np.asarray(vessel_direction, float)[:2]
    u = u / np.linalg.norm(u)
    p = gt.v["punctured"].astype(bool)
    tips = world_tip(run, gt.t)
    start = None
    for i in range(len(p)):
        if p[i] and (i == 0 or not p[i - 1]):
            start = i
        if p[i]:
            out[i] = float((tips[i] - tips[start]) @ u)
    return out




def known_force(v) -> np.ndarray:
    """Which force/estimate messages state a force (``v``: RunData.force.v): the valid ones, and the "no contact"
    verdicts, a known zero force, which the force node publishes with valid false and the covariance of the band
    they were judged in (ctr_msgs/TipForce; every other invalid estimate carries zeros)."""
    cov = np.asarray(v["cov"], float).reshape(-1, 4)
    return np.asarray(v["valid"]).astype(bool) | (np.abs(cov).sum(axis=1) > 0.0)


def contact_figures(run: RunData, ivs) -> dict:
    """After the first puncture, per mode (ORIENT, ADVANCE; ``ivs`` = mode_intervals): the true load on the tissue
    (|tip force| of the ground truth: mean and max [N]), the share of contact frames whose force estimate's 95 %
    band (+-1.96 sigma of its covariance along the normal) holds the true normal load (the component normal to
    the wire's true tip tangent), the RMS error [N] of the estimate's normal component against that true normal
    load (over the estimates that state a force), and the p95 relative error of |F| over the estimates in contact
    above 0.5 mN.
    Both count every estimate that states a force (known_force: a "no contact" verdict is the force 0 with its
    band, so at 1 mN true it is a miss of 100 %); an estimate that states none holds nothing.  Estimates and truth
    pair at identical stamps (the image's)."""
    out = {"contact_force_true_mean_n": {}, "contact_force_true_max_n": {}, "force_band_coverage": {},
           "force_magnitude_error_p95_rel_by_mode": {}, "force_normal_error_rms_n": {}, "force_contact_frames": {}}
    gt = run.gt
    if gt is None or not gt.v["punctured"].any():
        return out
    t_p = float(gt.t[np.argmax(gt.v["punctured"].astype(bool))])
    fresh = fresh_ground_truth(gt)
    for mode in (Mode.ORIENT, Mode.ADVANCE):
        name = mode_name(mode)
        spans = [(a, b) for m, a, b in ivs if m == mode and b > t_p]
        if not spans:
            continue
        inside = np.zeros(gt.t.shape, bool)
        for a, b in spans:
            inside |= (gt.t >= max(a, t_p)) & (gt.t <= b)
        load = np.linalg.norm(gt.v["force"][inside & fresh], axis=1)
        if load.size:
            out["contact_force_true_mean_n"][name] = float(np.mean(load))
            out["contact_force_true_max_n"][name] = float(np.max(load))
        if run.force is None:
            continue
        ft = run.force.t
        idx = np.clip(np.searchsorted(gt.t, ft), 0, len(gt.t) - 1)
        sel = (np.abs(gt.t[idx] - ft) < 1e-6) & inside[idx] & (gt.v["in_contact"][idx] > 0.5)
        if not sel.any():
            continue
        th = gt.v["tip_angle"][idx[sel]]
        nrm = np.stack([-np.sin(th), np.cos(th)], axis=1)
        f_true = np.sum(gt.v["force"][idx[sel]] * nrm, axis=1)
        f_est = np.sum(run.force.v["force"][sel] * nrm, axis=1)
        cov = run.force.v["cov"][sel].reshape(-1, 2, 2)
        sigma = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", nrm, cov, nrm), 0.0))
        valid = known_force(run.force.v)[sel]
        covered = valid & (np.abs(f_est - f_true) <= BAND_Z * sigma)
        out["force_band_coverage"][name] = float(np.mean(covered))
        out["force_contact_frames"][name] = int(sel.sum())
        if valid.any():
            out["force_normal_error_rms_n"][name] = float(np.sqrt(np.mean((f_est[valid] - f_true[valid]) ** 2)))
        mag_true = np.linalg.norm(gt.v["force"][idx[sel]], axis=1)
        ok = valid & (mag_true > 5e-4)
        if ok.any():
            rel = np.abs(run.force.v["magnitude"][sel][ok] - mag_true[ok]) / mag_true[ok]
            out["force_magnitude_error_p95_rel_by_mode"][name] = float(np.percentile(rel, 95))
    return out


def overforce_figures(used_t, force, cov, tick_t, feed_qdot, true_force, limit: float, z: float,
                      feed_bound=None) -> dict:
    """The over-force scene's figures (issue 19 acceptance 3): did the feed stop whenever the force estimate's
    95 % upper bound reached the limit, and how large did the true load get?

    used_t (m,) [s]: when each estimate could first be used by the control tick (the harness: its delivery; a
    bag: its arrival at the recorder), in time order; force (m, 2) [N] frame O and cov (m, 2, 2) [N^2] of each
    (rows with a non-finite entry, invalid estimates, are skipped); only the estimates to which ``limit`` [N]
    applies (pass those used in ADVANCE, the mode that feeds).  The bound is the supervisor's own formula,
    ctr_control.supervisor.force_upper_bound(F, S, z) = |F| + z sqrt(u^T S u).
    tick_t (n,) [s] the control ticks (the harness's ticks; a bag's servo_jv stamps), feed_qdot (n, 2) [m/s]
    their commanded guide_wire and stent_pusher velocities; true_force (k, 2) [N] the ground-truth load over the
    run (frame O; ctr_sim.world tip_force); feed_bound (n,) [N] or None: at each tick the force hold's bound of the
    guide wire's axial load (ctr_control.supervisor.FeedForceModel; 0 or nan: none), each tick at which it reaches
    the limit from below counts as a crossing too, used at that tick.

    Returns overforce_crossings: (used_t [s], bound [N], stop cycles) of each estimate whose bound >= limit, the
    stop cycles counted from the first tick at or after used_t to the first whose two feed commands are both zero
    (0: that tick already is; None: the feed never stops); overforce_crossing_t_s, overforce_crossing_bound_n:
    the first of them (nan: none); overforce_stop_cycles: the largest stop delay over them (None when one never
    stops or there is none); overforce_true_max_n: the largest |true load| (nan without truth)."""
    from ctr_control.supervisor import force_upper_bound

    out = {"overforce_crossings": [], "overforce_crossing_t_s": float("nan"),
           "overforce_crossing_bound_n": float("nan"), "overforce_stop_cycles": None,
           "overforce_true_max_n": float("nan")}
    tf = np.asarray(true_force, float).reshape(-1, 2)
    if tf.size:
        out["overforce_true_max_n"] = float(np.max(np.hypot(tf[:, 0], tf[:, 1])))
    tick_t = np.asarray(tick_t, float)
    zero = np.all(np.asarray(feed_qdot, float).reshape(-1, 2) == 0.0, axis=1)
    crossings = []
    for t, f, c in zip(np.asarray(used_t, float), np.asarray(force, float).reshape(-1, 2),
                       np.asarray(cov, float).reshape(-1, 2, 2)):
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(c))):
            continue
        bound = float(force_upper_bound(f, c, z))
        if bound >= limit:
            crossings.append((float(t), bound))
    if feed_bound is not None:
        fb = np.nan_to_num(np.asarray(feed_bound, float), nan=0.0)
        over = fb >= limit
        onsets = np.flatnonzero(over & ~np.concatenate(([False], over[:-1])))
        crossings += [(float(tick_t[k]), float(fb[k])) for k in onsets]
    for t, bound in sorted(crossings):
        k0 = int(np.searchsorted(tick_t, t - 1e-9))
        stopped = np.flatnonzero(zero[k0:])
        out["overforce_crossings"].append((t, bound, int(stopped[0]) if stopped.size else None))
    if out["overforce_crossings"]:
        out["overforce_crossing_t_s"], out["overforce_crossing_bound_n"], _ = out["overforce_crossings"][0]
        cycles = [c for _, _, c in out["overforce_crossings"]]
        out["overforce_stop_cycles"] = None if None in cycles else max(cycles)
    return out


def feed_bounds(run: RunData, feed_model, z: float, max_acceleration: float) -> np.ndarray | None:
    """The force hold's bound [N] of the guide wire's axial load at each servo_jv tick of a bag: measured_js (the
    guide wire's velocity and drive force) replayed through the compiled observer the controller runs
    (feed_model: ctr_control.supervisor.FeedForceModel), |f| + z std + its stopping margin at max_acceleration
    [m/s^2] (the guide wire's, robot.yaml), taken at each tick from the newest sample at or before it (0: none).
    None without the data."""
    enc = run.enc_js
    if feed_model is None or enc is None or "feed_v" not in enc.v or run.servo_t is None:
        return None
    obs = feed_model.observer()
    t, v, u = enc.t, enc.v["feed_v"], enc.v["feed_u"]
    b = np.zeros(len(t))
    for i in range(len(t)):
        obs.update(float(t[i]), float(v[i]), float(u[i]))
        if obs.valid and obs.stamp == t[i]:
            b[i] = obs.rest_bound(z) + obs.stop_margin(float(v[i]), float(max_acceleration))
    idx = np.searchsorted(t, run.servo_t, side="right") - 1
    return np.where(idx >= 0, b[np.clip(idx, 0, None)], 0.0)


def overforce_summary(run: RunData, limit: float, z: float, feed_model=None,
                      max_acceleration: float = float("nan")) -> dict:
    """overforce_figures for a demo bag: the force estimates that arrived in ADVANCE (controller/state's mode at
    their arrival), each at its arrival time (the earliest tick that can have used it), against servo_jv's feed
    commands by their stamps and the ground-truth load; plus overforce_reason, the first controller/state text
    naming the tip-force hold at or after the first crossing ('' if none).  Times [s] from the first
    controller/state message (as supervisor_reasons_first_s).  limit [N], z: the supervisor's force_limit and
    force_z; feed_model, max_acceleration: the guide wire's axial-load observer and the axis's largest deceleration
    [m/s^2] (feed_bounds; None: the image-based estimates alone).  {} when the bag lacks the estimates, the
    controller's state or servo_jv."""
    if run.force is None or run.state is None or run.servo_t is None or run.force_arrival is None:
        return {}
    arrival = run.force_arrival
    order = np.argsort(arrival, kind="stable")
    idx = np.clip(np.searchsorted(run.state.t, arrival[order], side="right") - 1, 0, len(run.state.t) - 1)
    adv = run.state.v["mode"][idx] == 2
    valid = run.force.v["valid"].astype(bool)[order] & adv
    sel = order[valid]
    fb = feed_bounds(run, feed_model, z, max_acceleration)
    if fb is not None:   # in ADVANCE only, as the estimates
        k = np.clip(np.searchsorted(run.state.t, run.servo_t, side="right") - 1, 0, len(run.state.t) - 1)
        fb = np.where(run.state.v["mode"][k] == 2, fb, 0.0)
    out = overforce_figures(arrival[sel], run.force.v["force"][sel], run.force.v["cov"][sel].reshape(-1, 2, 2),
                            run.servo_t, run.servo_feed,
                            run.gt.v["force"] if run.gt is not None else np.zeros((0, 2)), limit, z, feed_bound=fb)
    t_cross = out["overforce_crossing_t_s"]
    out["overforce_reason"] = next((str(text) for t, text in zip(run.state.t, run.state.v["fault"])
                                    if t >= t_cross - 1e-3 and "tip force hold" in str(text)), "") \
        if np.isfinite(t_cross) else ""
    t0 = float(run.state.t[0])
    out["overforce_crossing_t_s"] = t_cross - t0
    out["overforce_crossings"] = [(round(t - t0, 4), round(b, 5), c) for t, b, c in out["overforce_crossings"]]
    return out


def metrics(run: RunData, vessel_direction=None, wall_time_s: float | None = None) -> dict:
    """summary.json's figures (docs/architecture.md "Commands"); NaN where the run lacks the data.

    vision_tip_angle_rms_rad is taken over the frames whose tip direction an image can show to 0.3 deg: the wire
    not through the vessel wall, or through it with at least TIP_OBSERVABLE_LENGTH beyond the hole (l_in from
    inserted_length).  vision_tip_angle_rms_all_rad is over every frame (ground truth's tip angle being x_T from
    the puncture on), vision_frames_tip_unobservable the frames the first leaves out."""
    nan = float("nan")
    ivs = mode_intervals(run.state) if run.state is not None else []
    out: dict = _mode_metrics(run, ivs, vessel_direction)
    out.update(_vision_metrics(run, vessel_direction))
    out.update(_force_metrics(run))
    out["max_tip_force_n"] = (float(np.max(np.linalg.norm(run.gt.v["force"], axis=1)))
                              if run.gt is not None else nan)
    if run.state is not None:
        out.update(_control_metrics(run.state, ivs))
    if run.servo_t is not None and run.servo_t.size > 2:
        d = np.diff(run.servo_t)
        out["servo_period_p99_s"] = float(np.percentile(d, 99))
    world = next((v for k, v in run.diag.items() if "microscope" in k), {})
    out["stent_delivered"] = world.get("stent_delivered", "false").lower() == "true"
    out["punctured"] = bool(run.gt.v["punctured"].any()) if run.gt is not None else False
    out.update(_operator_metrics(run))
    out["latency_chain_s"] = latency_chain(run)
    out.update(contact_figures(run, ivs))
    if wall_time_s is not None:
        out["duration_s"] = float(wall_time_s)
    elif run.state is not None:
        out["duration_s"] = float(run.state.t[-1] - run.state.t[0])
    return out


def largest_excursion(points) -> float:
    """Largest distance [m] of the points (N, 2) [m] from the first: mode I's drift over one ORIENT interval of
    true tip positions (the demo's mode_orient_tip_drift_m and the harness's ClosedLoopLog.orient_tip_drift)."""
    p = np.asarray(points, float)
    return float(np.max(np.hypot(*(p - p[0]).T)))


def _mode_metrics(run: RunData, ivs, vessel_direction) -> dict:
    """The mode figures [m] from ground truth (world frame W, fresh samples only): mode I's drift, the largest tip
    displacement from its position at the start of each ORIENT interval; mode II's lateral error, the largest
    distance across x_T (vessel_direction, else the direction of travel), and the stage's travel meanwhile (the
    contact relief moves it; held, the figure says nothing)."""
    nan = float("nan")
    drift = []
    lateral = []
    travel = []
    fresh = fresh_ground_truth(run.gt) if run.gt is not None else None
    for mode, t0, t1 in ivs:
        if t1 - t0 < 0.2 or run.gt is None or run.true_js is None:
            continue
        ts = run.gt.t[(run.gt.t >= t0) & (run.gt.t <= t1) & fresh]
        if ts.size < 2:
            continue
        tips = world_tip(run, ts)
        if mode == Mode.ORIENT:
            drift.append(largest_excursion(tips))
        elif mode == Mode.ADVANCE:
            d = np.asarray(vessel_direction[:2] if vessel_direction is not None else
                           (tips[-1] - tips[0]), float)
            d = d / np.linalg.norm(d)
            rel = tips - tips[0]
            lateral.append(float(np.max(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]))))
            stage = run.true_js.at("stage", ts)[..., :2]
            travel.append(float(np.max(np.linalg.norm(stage - stage[0], axis=1))))
    return {"mode_orient_tip_drift_m": max(drift) if drift else nan,
            "mode_advance_lateral_error_m": max(lateral) if lateral else nan,
            "mode_advance_stage_travel_m": max(travel) if travel else nan}


def _vision_metrics(run: RunData, vessel_direction) -> dict:
    """Vision against ground truth at identical stamps (the simulator stamps truth like the image): the tip angle's
    RMS error [rad] where an image can show it and over every frame, the exit angle's (theta_L1 at the angle
    tube's exit A: the angle the force fit starts the wire at) over every valid frame [rad], the tip position's
    [m] in W (the encoders' stage plus the observed tip against the true stage plus the true tip), the frame
    counts."""
    out: dict = {}
    nan = float("nan")
    if run.obs is None or run.gt is None:
        out["vision_tip_angle_rms_rad"] = out["vision_tip_position_rms_m"] = out["vision_exit_angle_rms_rad"] = nan
        return out
    valid = run.obs.v["valid"].astype(bool)
    t = run.obs.t[valid]
    idx = np.searchsorted(run.gt.t, t)
    idx = np.clip(idx, 0, len(run.gt.t) - 1)
    same = np.abs(run.gt.t[idx] - t) < 1e-6
    t, idx = t[same], idx[same]
    ang_err = run.obs.v["tip_angle"][valid][same] - run.gt.v["tip_angle"][idx]
    ang_err = (ang_err + np.pi) % (2 * np.pi) - np.pi
    l_in = inserted_length(run, vessel_direction)[idx]
    seen = ~run.gt.v["punctured"][idx].astype(bool) | (l_in >= TIP_OBSERVABLE_LENGTH)
    out["vision_tip_angle_rms_rad"] = float(np.sqrt(np.mean(ang_err[seen] ** 2))) if seen.any() else nan
    out["vision_tip_angle_rms_all_rad"] = float(np.sqrt(np.mean(ang_err ** 2))) if t.size else nan
    out["vision_frames_tip_unobservable"] = int((~seen).sum())
    exit_err = run.obs.v["exit_angle"][valid][same] - run.gt.v["exit_angle"][idx]
    exit_err = (exit_err + np.pi) % (2 * np.pi) - np.pi
    exit_err = exit_err[np.isfinite(exit_err)]
    out["vision_exit_angle_rms_rad"] = float(np.sqrt(np.mean(exit_err ** 2))) if exit_err.size else nan
    if run.enc_js is not None and run.true_js is not None and t.size:
        obs_w = run.enc_js.at("stage", t)[:, :2] + run.obs.v["tip"][valid][same]
        gt_w = run.true_js.at("stage", t)[:, :2] + run.gt.v["tip"][idx]
        out["vision_tip_position_rms_m"] = float(np.sqrt(np.mean(np.sum((obs_w - gt_w) ** 2, axis=1))))
    else:
        out["vision_tip_position_rms_m"] = nan
    out["vision_frames_valid"] = int(valid.sum())
    out["vision_frames_total"] = int(valid.size)
    return out


def _force_metrics(run: RunData) -> dict:
    """The force estimate against ground truth while in contact (true |F| > 0.5 mN): the p95 of |F|'s relative
    error and the samples it is taken over."""
    if run.force is None or run.gt is None:
        return {"force_magnitude_error_p95_rel": float("nan")}
    fv = known_force(run.force.v)
    t = run.force.t[fv]
    contact = run.gt.at("in_contact", t) > 0.5 if t.size else np.array([], bool)
    truth = np.linalg.norm(run.gt.at("force", t), axis=1) if t.size else np.array([])
    sel = contact & (truth > 5e-4)
    rel = np.abs(run.force.v["magnitude"][fv][sel] - truth[sel]) / truth[sel]
    return {"force_magnitude_error_p95_rel": float(np.percentile(rel, 95)) if rel.size else float("nan"),
            "force_samples_in_contact": int(rel.size)}


def _control_metrics(state: Series, ivs) -> dict:
    """The control loop as the controller measured it (controller/state, 50 Hz; the minimum and maximum over the
    steady part, after the first 5 samples): rate [Hz], period p99 [s]; the FAULTs, the supervisor's reasons
    (total and first time [s]) and the mode timeline."""
    nan = float("nan")
    out: dict = {}
    rate = state.v["rate"]
    ok = rate > 0
    out["control_rate_hz"] = float(np.median(rate[ok])) if ok.any() else nan
    out["control_rate_min_hz"] = float(np.min(rate[ok][5:])) if ok.sum() > 5 else nan
    out["control_period_p99_s"] = float(np.median(state.v["p99"][ok])) if ok.any() else nan
    out["control_period_p99_max_s"] = float(np.max(state.v["p99"][ok][5:])) if ok.sum() > 5 else nan
    out["faults"] = sorted({str(f) for f, m in zip(state.v["fault"], state.v["mode"]) if m == 3 and f})
    t_first, reasons = float(state.t[0]), supervisor_reasons(state)
    out["supervisor_reasons_s"] = {k: round(total, 3) for k, total, _ in reasons}
    out["supervisor_reasons_first_s"] = {k: round(first - t_first, 3) for k, _, first in reasons}
    out["mode_timeline"] = [(mode_name(m), round(a, 3), round(b, 3)) for m, a, b in ivs]
    return out


def _operator_metrics(run: RunData) -> dict:
    """The scripted operator's waits (ctr_sim.joystick_script.WatchfulPlayer, its node's last diagnostics): how
    long the script stood still for holds and FAULTs [s], and how many FAULTs it reset (absent: a time-based
    script)."""
    joystick = next((v for k, v in run.diag.items() if "joystick" in k), {})
    if "paused_s" not in joystick:
        return {}
    return {"operator_paused_s": float(joystick["paused_s"]),
            "operator_fault_resets": int(float(joystick.get("fault_recoveries", 0))),
            "operator_gave_up": str(joystick.get("gave_up", ""))}   # why it stopped the procedure; "" = it did not


def figures(run: RunData, out_dir: Path, vessel_direction=None) -> list[Path]:
    """Write the report's PNG figures into out_dir; return their paths.  One function draws each (None where the
    run lacks its data): the tip path, vision's tip angle, the force, the mode timeline, the control period, the
    frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    paths = []
    ivs = mode_intervals(run.state) if run.state is not None else []
    for name, draw in (("tip_path.png", _tip_path_figure), ("vision_angle.png", _vision_angle_figure),
                       ("force.png", _force_figure), ("modes.png", _modes_figure),
                       ("control_period.png", _control_period_figure), ("frames.png", _frames_figure)):
        fig = draw(plt, run, ivs, vessel_direction)
        if fig is None:
            continue
        p = out_dir / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


_MODE_COLORS = {0: "0.6", 1: "tab:blue", 2: "tab:green", 3: "tab:red"}


def _tip_path_figure(plt, run: RunData, ivs, vessel_direction):
    """The tip's path in W [mm] (ground truth) coloured by mode; a circle at mode I's reference, the x_T line
    (vessel_direction, else the direction of travel) from each mode II interval's start."""
    if run.gt is None or run.true_js is None:
        return None
    colors = _MODE_COLORS
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for mode, t0, t1 in ivs:
        ts = run.gt.t[(run.gt.t >= t0) & (run.gt.t <= t1)]
        if ts.size < 2:
            continue
        w = world_tip(run, ts) * 1e3
        ax.plot(w[:, 0], w[:, 1], color=colors.get(mode, "k"), lw=1.5,
                label=mode_name(mode) if mode_name(mode) not in ax.get_legend_handles_labels()[1] else None)
        if mode == Mode.ORIENT:
            ax.plot(*w[0], "o", color=colors[1], mfc="none", ms=10)
        if mode == Mode.ADVANCE:
            d = np.asarray(vessel_direction[:2] if vessel_direction is not None else w[-1] - w[0], float)
            d = d / np.linalg.norm(d)
            L = max(np.linalg.norm(w[-1] - w[0]), 0.5)
            ax.plot([w[0, 0], w[0, 0] + d[0] * L], [w[0, 1], w[0, 1] + d[1] * L], "--", color=colors[2],
                    lw=0.8, label="x_T line")
    ax.set_xlabel("x_W [mm]")
    ax.set_ylabel("y_W [mm]")
    ax.set_title("Tip path (ground truth) by mode; circle = mode I reference")
    ax.axis("equal")
    ax.legend(loc="best", fontsize=8)
    return fig


def _vision_angle_figure(plt, run: RunData, ivs, vessel_direction):
    """Vision's tip angle theta_L2 [deg] against ground truth over time, and its error."""
    if run.obs is None or run.gt is None:
        return None
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    t0 = run.gt.t[0]
    ax[0].plot(run.gt.t - t0, np.degrees(run.gt.v["tip_angle"]), "k-", lw=1, label="ground truth")
    v = run.obs.v["valid"].astype(bool)
    ax[0].plot(run.obs.t[v] - t0, np.degrees(run.obs.v["tip_angle"][v]), ".", ms=3, label="vision")
    ax[0].set_ylabel("tip angle theta_L2 [deg]")
    ax[0].legend(fontsize=8)
    err = np.degrees(run.obs.v["tip_angle"][v] - run.gt.at("tip_angle", run.obs.t[v]))
    ax[1].plot(run.obs.t[v] - t0, err, ".", ms=3)
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_ylabel("vision error [deg]")
    ax[1].set_xlabel("time [s]")
    return fig


def _force_figure(plt, run: RunData, ivs, vessel_direction):
    """The estimated |F| [mN] with its 95 % band (the covariance along the estimate's direction) against the
    true |F| over time."""
    if run.force is None or run.gt is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 3.8))
    t0 = run.gt.t[0]
    truth = np.linalg.norm(run.gt.v["force"], axis=1)
    ax.plot(run.gt.t - t0, truth * 1e3, "k-", lw=1, label="ground truth |F|")
    v = run.force.v["valid"].astype(bool)
    f = run.force.v["force"][v]
    cov = run.force.v["cov"][v].reshape(-1, 2, 2)
    mag = run.force.v["magnitude"][v]
    u = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
    sd = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", u, cov, u), 0.0))
    tt = run.force.t[v] - t0
    ax.plot(tt, mag * 1e3, ".", ms=3, color="tab:orange", label="estimate |F|")
    ax.fill_between(tt, (mag - 1.96 * sd) * 1e3, (mag + 1.96 * sd) * 1e3, color="tab:orange", alpha=0.25,
                    label="95 % band")
    ax.set_ylim(bottom=0, top=max(1.5 * truth.max() * 1e3, 1.0))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip force [mN]")
    ax.legend(fontsize=8)
    return fig


def _modes_figure(plt, run: RunData, ivs, vessel_direction):
    """The controller's mode over time, one bar per interval (named when longer than 2 s)."""
    if not ivs:
        return None
    fig, ax = plt.subplots(figsize=(8, 1.6))
    t0 = run.state.t[0]
    for mode, a, b in ivs:
        ax.barh(0, b - a, left=a - t0, color=_MODE_COLORS.get(mode, "k"), edgecolor="none")
        if b - a > 2:
            ax.text((a + b) / 2 - t0, 0, mode_name(mode), ha="center", va="center", color="w",
                    fontsize=8)
    ax.set_yticks([])
    ax.set_xlabel("time [s]")
    ax.set_title("Controller mode")
    return fig


def _control_period_figure(plt, run: RunData, ivs, vessel_direction):
    """The histogram of the control period [ms] from servo_jv's stamps (clipped at 3 ms), with its p99."""
    if run.servo_t is None or run.servo_t.size <= 10:
        return None
    d = np.diff(run.servo_t) * 1e3
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.hist(np.clip(d, 0, 3), bins=120, color="tab:blue")
    ax.set_yscale("log")
    ax.axvline(np.percentile(d, 99), color="tab:red", lw=1, label=f"p99 {np.percentile(d, 99):.3f} ms")
    ax.set_xlabel("control period (servo_jv stamps) [ms]")
    ax.set_ylabel("ticks")
    ax.legend(fontsize=8)
    return fig


def _frames_figure(plt, run: RunData, ivs, vessel_direction):
    """The sampled microscope frames side by side, each with its time from the run's start."""
    if not run.frames:
        return None
    k = len(run.frames)
    fig, axes = plt.subplots(1, k, figsize=(3.3 * k, 2.8))
    axes = np.atleast_1d(axes)
    for ax, (t, img) in zip(axes, run.frames):
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
        ax.set_title(f"t = {t - (run.gt.t[0] if run.gt is not None else 0):.1f} s", fontsize=8)
        ax.axis("off")
    return fig


CONTACT_KEYS = ("contact_force_true_mean_n", "contact_force_true_max_n", "force_band_coverage",
                "force_magnitude_error_p95_rel_by_mode", "force_normal_error_rms_n", "force_contact_frames")


OVERFORCE_KEYS = ("overforce_crossings", "overforce_crossing_t_s", "overforce_crossing_bound_n",
                  "overforce_stop_cycles", "overforce_true_max_n", "overforce_reason")


def _timing_sections(summary: dict) -> list[str]:
    """report.md's CPU and latency sections: each node's share of a core, the machine's speed in the same run and
    the shares at the budgets' core speed; the latency chain with its p95 at that speed."""
    lines = []
    if summary.get("cpu_share"):
        lines += ["", "## CPU over the procedure (/proc; 1.0 = one core)", "", "| process | share of a core |",
                  "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in sorted(summary["cpu_share"].items(), key=lambda kv: -(kv[1] or 0))]
        lines.append(f"| **total** | {summary.get('cpu_share_total', float('nan')):.3f} |")
        ref = summary.get("cpu_reference_work_s") or {}
        if ref:
            lines += ["", "The machine's speed in the same run (ctr_common.proc.reference_work_s, CPU time of one "
                      "fixed piece of work; larger = a slower core): "
                      + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in ref.items()) + "."]
        scaled = summary.get("cpu_share_at_budget_speed") or {}
        if scaled:
            lines += ["", f"This core was {summary.get('speed_factor', float('nan')):.2f} x slower than the one the "
                      "budgets were set on (ctr_common.proc.BUDGET_REFERENCE_WORK_S); at that speed: "
                      + ", ".join(f"{k} {v:.3f}" for k, v in sorted(scaled.items(), key=lambda kv: -kv[1])) + "."]
    if summary.get("latency_chain_s"):
        lines += ["", "## Latency chain from the image's stamp", "", "| link | p50 [ms] | p95 [ms] |", "|---|---|---|"]
        lines += [f"| {k} | {v['p50'] * 1e3:.1f} | {v['p95'] * 1e3:.1f} |"
                  for k, v in summary["latency_chain_s"].items()]
        lat = summary.get("latency_p95_at_budget_speed_s") or {}
        if lat:
            lines += ["", "p95 at the budgets' core speed (divided by the speed factor): "
                      + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in lat.items()) + "."]
    return lines


def write_report(run_dir, summary: dict, figure_paths: list[Path]) -> Path:
    """report.md with the summary table and the figures."""
    run_dir = Path(run_dir)
    lines = ["# ctr-stent demo run", "", f"Run folder: `{run_dir}`", "", "| figure | value |", "|---|---|"]
    tables = ("mode_timeline", "supervisor_reasons_s", "supervisor_reasons_first_s", "cpu_share", "latency_chain_s",
              "cpu_share_at_budget_speed", "latency_p95_at_budget_speed_s", "bag_messages_lost",
              *CONTACT_KEYS, *OVERFORCE_KEYS)
    for k, v in summary.items():
        if k in tables:
            continue
        lines.append(f"| {k} | {v:.6g} |" if isinstance(v, float) else f"| {k} | {v} |")
    lost = {t: n for t, n in (summary.get("bag_messages_lost") or {}).items() if n}
    if "bag_messages_lost" in summary:
        lines += ["", "## The record", ""]
        lines += (["The bag is complete: no topic lost a message (publishers' sequence numbers)."] if not lost else
                  ["**The bag is incomplete** (the procedure's own figures above come from the live run where the "
                   "bag lacks them). Messages lost per topic:", "", "| topic | lost |", "|---|---|"]
                  + [f"| {t} | {n} |" for t, n in sorted(lost.items())])
    if "overforce_true_max_n" in summary:
        cycles = summary.get("overforce_stop_cycles")
        lines += ["", "## Over-force scene (the channel blocked)", "",
                  "Each force estimate that arrived in ADVANCE with its 95 % upper bound (the supervisor's formula) at "
                  "or above the force limit, and how many control cycles (servo_jv samples from its arrival) until "
                  "both feed commands were zero; the true load is the ground truth's largest |tip force| of the run.",
                  "", "| figure | value |", "|---|---|",
                  f"| first crossing at [s from the start] | "
                  f"{summary.get('overforce_crossing_t_s', float('nan')):.3f} |",
                  f"| its bound [mN] | {summary.get('overforce_crossing_bound_n', float('nan')) * 1e3:.2f} |",
                  f"| stop delay, largest [cycles] | {'never stopped or no crossing' if cycles is None else cycles} |",
                  f"| true load, largest [mN] | {summary.get('overforce_true_max_n', float('nan')) * 1e3:.2f} |",
                  f"| the controller's reason | {summary.get('overforce_reason') or '-'} |"]
        crossings = summary.get("overforce_crossings") or []
        if crossings:
            lines += ["", "| estimate arrived [s from the start] | bound [mN] | feed stopped after [cycles] |",
                      "|---|---|---|"]
            lines += [f"| {t:.3f} | {b * 1e3:.2f} | {c} |" for t, b, c in crossings]
    if any(summary.get(k) for k in CONTACT_KEYS):
        modes = sorted({m for k in CONTACT_KEYS for m in (summary.get(k) or {})})
        lines += ["", "## After the puncture, per mode", "", "| figure | " + " | ".join(modes) + " |",
                  "|---|" + "---|" * len(modes)]
        for k in CONTACT_KEYS:
            vals = summary.get(k) or {}
            lines.append(f"| {k} | " + " | ".join(f"{vals[m]:.4g}" if m in vals else "-" for m in modes) + " |")
    lines += _timing_sections(summary)
    if "mode_timeline" in summary:
        lines += ["", "## Mode timeline", "", "| mode | start [s] | end [s] |", "|---|---|---|"]
        t0 = summary["mode_timeline"][0][1] if summary["mode_timeline"] else 0
        lines += [f"| {m} | {a - t0:.2f} | {b - t0:.2f} |" for m, a, b in summary["mode_timeline"]]
    if summary.get("supervisor_reasons_s"):
        first = summary.get("supervisor_reasons_first_s", {})
        lines += ["", "## What the controller reported (holds, refusals, saturations)", "",
                  "Time with each reason in controller/state's `fault` field (the text before its first ':').", "",
                  "| reason | total [s] | first at [s] |", "|---|---|---|"]
        lines += [f"| {k} | {v:.2f} | {first.get(k, float('nan')):.2f} |"
                  for k, v in summary["supervisor_reasons_s"].items()]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figure_paths]
    p = run_dir / "report.md"
    p.write_text("\n".join(lines) + "\n")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    run_dir = Path(argv[0])
    run = load_run(run_dir / "bag")
    summary = metrics(run)
    figs = figures(run, run_dir)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    print(write_report(run_dir, summary, figs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
