"""Rendered frames of the wire through the hole it punctured, with the world's truth: the force pipeline's in-vessel
test material (bench/bench_force_rendered.py, ctr_force/test/test_in_vessel_rendered.py).

Pure module (no rclpy).  Each sequence is the closed-loop harness's own objects (ctr_sim.closed_loop.ClosedLoop on
scene.yaml, the elastica World whose tip load at H the poses are built from, from its ``procedure``: the world,
the microscope's renderer with its defects and noise, vision's pipeline as the suite configures it),
driven without the controller: the stage pokes the agar at the vessel entry until the world
punctures it (ctr_sim.world: N >= the puncture threshold), then the joints move in small steps (the world's
equilibria are history-dependent) through the sequence's poses, and each pose is rendered (frame k's noise from the
renderer's seed and k) and segmented as the vision node does in ORIENT / ADVANCE (load_in_vessel transverse, the
last frame's hole as the hint).  Encoders = carriage positions (no backlash: the frames are static poses), and the
world is updated without time (no insertion speed, so no seed-004 friction along the wire: the hole's load is
transverse to the wire at H).

A pose is (theta_1, d, F, l_II): the angle tube turned to theta_1 [rad] (l_I = r_I theta_1), the stage placed so
that the exit A lies a distance d [m] behind the hole H along the exit tangent, moved across it by the linear
cantilever's deflection for a transverse load F [N] (delta = -F d^3 / (3 EI); the world's exact solve gives the
true load, about F), and the wire's free length l_II [m] (the inserted length l_in = l_II - s_H, s_H the world's
loaded length A..H).  Two kinds of sequence, alternately:
  "advance" (mode ADVANCE): theta_1 and d fixed, the wire fed from l_in ~0.3-0.6 mm to ~2.5-3 mm;
  "orient" (mode ORIENT): l_II fixed, the angle tube turning from ~8-14 deg to ~28-34 deg and A moving up to
           0.3 mm closer to H (s_H shrinks, l_in grows with no feed: the stage's part of the turn);
and in both the load sweeping evenly from one sign's ``max_load`` to the other's (a random phase; the sweep's
direction alternating every two sequences).

Truth per frame (frame O, SI units): the world's tip load (at H), its normal component along
(-sin theta, cos theta), theta the true tip angle (ctr_sim.report.contact_figures' convention), |F|, H, l_in, s_H,
the exit A and its angle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ctr_common.inputs import MODE_ADVANCE, MODE_ORIENT
from ctr_sim.closed_loop import ClosedLoop, ClosedLoopParams, procedure_settings, seen_wire, vision_output
from ctr_sim.world import default_scene_path

STAGE_STEP = 10e-6      # [m] largest stage step between world updates
JOINT_STEP = 50e-6      # [m] largest angle-tube / wire step between world updates
POKE_STEP = 5e-6        # [m] stage_x step of the poke
POKE_Y = -0.3e-3        # [m] stage_y of the poke: the tip meets the agar within the vessel's half diameter of its entry


@dataclass
class HoleFrame:
    """One rendered frame through the hole: what the force node gets and the world's truth.

    sequence, index: the sequence and the frame's place in it; kind "advance" | "orient"; mode: the controller's
    (ctr_common.inputs MODE_ADVANCE / MODE_ORIENT); image: mono8 (H, W); stage [m] (x, y) frame W (= encoders);
    guide_wire [m] the free length l_II (the encoder); vision: ctr_sim.closed_loop.vision_output's dict (frame O);
    force [N] (2,) the true load at H, frame O; normal [N] its component along (-sin tip_angle, cos tip_angle);
    magnitude [N]; tip_angle, exit_angle [rad]; exit, hole [m] frame O; inserted_length l_in, loaded_length s_H [m];
    angle_tube [rad] theta_1."""

    sequence: int
    index: int
    kind: str
    mode: int
    image: np.ndarray
    stage: np.ndarray
    guide_wire: float
    vision: dict
    force: np.ndarray
    normal: float
    magnitude: float
    tip_angle: float
    exit_angle: float
    exit: np.ndarray
    hole: np.ndarray
    inserted_length: float
    loaded_length: float
    angle_tube: float


def _move(world, q0: dict, q1: dict):
    """World updates from joints q0 to q1 [m] in steps of at most STAGE_STEP / JOINT_STEP; the last state."""
    stage = max(abs(q1[k] - q0[k]) for k in ("stage_x", "stage_y")) / STAGE_STEP
    other = max(abs(q1[k] - q0[k]) for k in ("angle_tube", "guide_wire")) / JOINT_STEP
    steps = max(1, int(math.ceil(max(stage, other))))
    st = None
    for a in np.linspace(0.0, 1.0, steps + 1)[1:]:
        st = world.update({k: q0[k] + (q1[k] - q0[k]) * a for k in q0})
        if not st.punctured:
            raise RuntimeError("the tip came out of the hole on the way to a pose")
    return st


def puncture(cl: ClosedLoop, joints: dict):
    """Poke the agar with the harness's world from ``joints`` (updated in place [m]): the stage to POKE_Y, then
    along +x_W until the world punctures.  Returns the hole H [m] in frame W."""
    w = cl.world
    st = w.update(joints)
    for y in np.linspace(joints["stage_y"], POKE_Y, 11)[1:]:
        joints["stage_y"] = float(y)
        st = w.update(joints)
    for _ in range(2000):
        if st.punctured:
            return st.hole + st.origin_in_world[:2]
        joints["stage_x"] += POKE_STEP
        st = w.update(joints)
    raise RuntimeError("the poke did not puncture")


def pose_joints(cl: ClosedLoop, hole_w, theta1: float, d: float, load: float, guide_wire: float) -> dict:
    """The joints [m] of a pose (module docstring): angle tube at theta1 [rad], the exit A a distance d [m] behind
    the hole H (frame W) along the exit tangent, moved across it by -load d^3 / (3 EI) (load [N]), free length
    guide_wire [m]."""
    r, ei = cl.robot.angle_tube_radius, cl.robot.wire_EI
    a_o = r * np.array([math.sin(theta1), 1.0 - math.cos(theta1)])
    th_e = theta1 - cl.world.exit_angle_deficit(theta1)
    t = np.array([math.cos(th_e), math.sin(th_e)])
    nrm = np.array([-t[1], t[0]])
    stage = np.asarray(hole_w, float) - d * t - load * d ** 3 / (3.0 * ei) * nrm - a_o
    return dict(stage_x=float(stage[0]), stage_y=float(stage[1]), stage_z=0.0, angle_tube=theta1 * r,
                stent_pusher=0.0, guide_wire=float(guide_wire))


def sequence_poses(rng, kind: str, count: int, max_load: float, sign: float) -> list:
    """(theta_1 [rad], d [m], load [N], l_II [m]) of the ``count`` poses of one sequence (module docstring)."""
    deg = math.radians
    f = sign * max_load * (2.0 * (np.arange(count) + rng.uniform(0.0, 1.0)) / count - 1.0)   # a random phase
    if kind == "advance":
        th = np.full(count, deg(rng.uniform(22.0, 34.0)))
        d = np.full(count, rng.uniform(1.3e-3, 2.0e-3))
        l_in = np.linspace(rng.uniform(0.3e-3, 0.6e-3), rng.uniform(2.5e-3, 3.0e-3), count)
        l2 = d + l_in
    else:
        th = np.linspace(deg(rng.uniform(8.0, 14.0)), deg(rng.uniform(28.0, 34.0)), count)
        d0 = rng.uniform(1.4e-3, 2.0e-3)
        d = np.linspace(d0, d0 - rng.uniform(0.0, 0.3e-3), count)
        l2 = np.full(count, d0 + rng.uniform(0.3e-3, 2.7e-3))
    return list(zip(th.tolist(), d.tolist(), f.tolist(), l2.tolist()))


def through_hole_frames(sequences: int = 6, per_sequence: int = 8, seed: int = 0, max_load: float = 10e-3):
    """Yield HoleFrame's: ``sequences`` sequences (advance and orient alternately) of ``per_sequence`` frames,
    loads sweeping +-max_load [N]; everything seeded by ``seed`` (the poses and the renderer's seed, frame k's
    noise from k)."""
    rng = np.random.default_rng([seed, 19])
    ps = procedure_settings(default_scene_path())
    k = 0
    for j in range(sequences):
        kind = ("advance", "orient")[j % 2]
        cl = ClosedLoop(scene=default_scene_path(), params=ClosedLoopParams(initial_joints=ps["initial_joints"],
                                                camera_origin_px=ps["camera_origin_px"], seed=seed + j))
        q = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, angle_tube=0.0, stent_pusher=0.0,
                 guide_wire=cl.robot.wire_free_length)
        q.update(ps["initial_joints"])
        hole_w = puncture(cl, q)
        poses = sequence_poses(rng, kind, per_sequence, max_load, 1.0 if j % 4 < 2 else -1.0)
        mode = MODE_ADVANCE if kind == "advance" else MODE_ORIENT
        # feed the wire first at the puncture's pose, so that the turn to the first pose keeps the tip in the hole
        fed = dict(q, guide_wire=max(q["guide_wire"], poses[0][3]))
        _move(cl.world, q, fed)
        q = fed
        for i, pose in enumerate(poses):
            target = pose_joints(cl, hole_w, *pose)
            st = _move(cl.world, q, target)
            q = target
            stage = np.array([q["stage_x"], q["stage_y"]])
            image = cl.renderer.render(cl.render_scene(st), frame=k)
            seen = vision_output(cl.vision.process(image, stage, mode))
            th = float(st.tip_angle)
            nrm = np.array([-math.sin(th), math.cos(th)])
            yield HoleFrame(sequence=j, index=i, kind=kind, mode=mode, image=image, stage=stage,
                            guide_wire=q["guide_wire"], vision=seen, force=st.tip_force.copy(),
                            normal=float(st.tip_force @ nrm), magnitude=float(np.linalg.norm(st.tip_force)),
                            tip_angle=th, exit_angle=float(st.exit_angle), exit=st.exit.copy(), hole=st.hole.copy(),
                            inserted_length=float(q["guide_wire"] - st.beam_length),
                            loaded_length=float(st.beam_length), angle_tube=pose[0])
            k += 1


def run_estimates(frames, make_estimator) -> list:
    """The force estimates of ``frames`` (HoleFrame's, in order) as a force node would make them: a fresh estimator
    ``make_estimator()`` per sequence (e.g. a ctr_force.pipeline.ForcePipeline; anything with its
    ``estimate(observation, length, mode)``), fed vision's observation (stamps 0.1 s apart), the wire's free
    length and the mode.  Returns one (ForceOutput, wall time [s]) per frame, (None, nan) where vision saw nothing
    valid."""
    out, est, seq = [], None, None
    for k, f in enumerate(frames):
        if f.sequence != seq:
            est, seq = make_estimator(), f.sequence
        if not f.vision["valid"]:
            out.append((None, math.nan))
            continue
        obs = seen_wire(f.vision, 0.1 * k)
        t0 = time.perf_counter()
        res = est.estimate(obs, f.guide_wire, f.mode)
        out.append((res, time.perf_counter() - t0))
    return out
