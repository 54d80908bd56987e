"""The simulator's world: the guide wire's static equilibrium against tissue, puncture, the vessel and the stent.

Pure module (numpy/scipy, no rclpy, no clock).  ``World(robot, scene).update(true_joints, t=None)`` takes the TRUE
(carriage) joint positions of ctr_sim.axes (backlash included) and returns a WorldState with everything
SimGroundTruth (docs/architecture.md) needs.  History matters (stick/slip anchor, puncture, stent), so call it in time
order.

Frames (docs/architecture.md): W = stage frame; frame O = W translated by the true stage position (x, y, z); planar
model in the x-y plane (stage_z moves the robot out of the image plane and does not change the planar contact).  The
angle tube is the circular arc A = r_I (sin t1, 1 - cos t1), t1 = l_I / r_I (docs/architecture.md "Robot model").

Mechanics (all quasi-static, SI units):
* Exit-angle deficit (seed 000 Sec. 6.1, Fig. 17(e) and eq. 28: "the bore size of the angle adjustment tube was
  bigger than the outer diameter of the inner tube pair ... a slight decrease in the actual angle of the guide
  wire").  A straight inner pair in a curved bore of radius r_I with diametral clearance c can tilt against the
  bore tangent by at most phi = acos(1 - c / r_I) ~ sqrt(2 c / r_I) (a chord touching the outer wall at both ends
  spans 2 phi of arc).  The wire leaves A at exit_angle = t1 - g * min(phi, t1), g in [0, 1] a scene parameter
  (``bore.deficit_gain``); the seed gives no model, only the observed effect.
* The wire beyond A (length l_II) is the exact large-deflection cantilever of seed 000 Appendix
  (ctr_kinematics.beam, Howell's sign) clamped at A with tangent exit_angle, loaded only at its tip.
* Free: no load (straight wire).  Contact with the tissue surface (a line through ``surface.point`` with unit
  normal ``surface.normal``, frame W, normal pointing out of the tissue): the tip load F = N n + T t (t the surface
  tangent) is the root of a 2-D system on the beam model.  Stick: tip at the anchor point; valid while
  N > 0 and |T| <= mu N.  Slip: |T| = mu N opposing the sticking tendency and the tip on the surface; the anchor
  follows the tip.  N <= 0: the wire lifts off.  Only the tip touches (the wire's body is not checked).
* Puncture: when N >= ``puncture.force_threshold`` (seed 000 Sec. 5: ~20 mN) with the contact point within half a
  vessel diameter of ``vessel.entry`` (along the surface).  The hole H is fixed from then on.
* Inside the vessel (simplifications, stated because the planar tip-loaded beam cannot carry a distributed
  load): the wire between A and H is the exact cantilever of length s_H with its end on H; beyond H the wire lies
  straight along the vessel axis x_T (the channel guides it; the bend at the hole, the depth of the vessel and
  the lumen clearance are neglected).  The hole carries the tissue load: transverse to the wire, any value;
  along the wire, the seed 004 viscous friction of the inserted part, v_f v l_in (eqs. 5, 8: friction density
  F_f = v_f v), so F . t_H = -v_f v l_in with v = d l_in / dt from successive updates (0 without t).  Three
  unknowns (the load P, n and s_H), three equations.  The seed 004 elastic foundation only acts on a deviation
  from the channel axis, which this model does not have; its cutting force is what the puncture threshold
  stands for (no cutting in the lumen).  If the tip comes back out of the hole, the wire is free again
  (World.wire_depth then gives the tip's distance from that hole, what the scripted operator watches).
* Channel blockage (``vessel.blockage_depth`` d_b [m] from H along x_T, absent or null: none): an obstacle across
  the lumen that the tip meets once l_in > d_b, a penalty spring of ``vessel.blockage_stiffness`` k_b [N/m]
  (the obstacle's compliance; the tip penetrates it by the load / k_b).  Its load k_b (l_in - d_b) on the tip,
  along -x_T, reaches H through the straight inserted part as a compression along the wire, so the axial
  equation above becomes F . t_H = -v_f v l_in - k_b max(l_in - d_b, 0); tip_force then carries it too
  (WorldState.blockage_force is the obstacle's share alone).
* Stent (seed 000 Sec. 6.2): a sleeve on the wire, position sigma = distance of its proximal end from A along the
  wire.  It rides with the wire's material (sigma = l_II + u, u fixed), is pushed, never pulled, by the stent
  pusher whose end is at l_s - l_I from A, and once its proximal end is past the hole it stays in the vessel
  (fixed distance from H along x_T) while the wire moves; sigma >= l_II means it has left the wire.  A stent
  delivered into the vessel stays there when the wire is withdrawn through the hole (seed 000 Fig. 5 (f), Sec.
  6.2): WorldState.stent_point (its proximal end, frame O) keeps its world position, stent_in_vessel stays True,
  stent_on_wire is False and stent_position reports l_II.

tip_force is the force the tissue exerts ON the wire tip (at H when punctured), frame O, N; it is the load of
the beam model, so force sensing (ctr_force) should recover it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ctr_common.config import config_file
from ctr_common.contract import JOINT_NAMES
from ctr_common.validate import load_yaml
from scipy.optimize import brentq, root

from ctr_kinematics.beam import cantilever_from_load, solve_cantilever

FREE, CONTACT, PUNCTURED = "free", "contact", "punctured"
MODELS = ("elastica", "rod")  # scene.yaml ``model``: the world's mechanics (make_world)
ANGLE_TUBE_UNDERSHOOT = 20e-6  # [m] angle_tube below 0 by up to this (PID undershoot at the limit) reads as 0
# [N/m] default penalty stiffness of a channel blockage (scene.yaml vessel.blockage_stiffness): 0.1 mm of feed
# against it builds 50 mN, well above the controller's 15 mN force hold
BLOCKAGE_STIFFNESS = 500.0
# [m] how far the wire's tip must be out of the hole before the scripted operator takes it as out of the vessel
# (Scene.operator_conditions wire_out_of_vessel): 5 px of the microscope (20 um/px), a gap seen on the image rather
# than a tip still at the hole's lip, which would drag the tissue when the stage rises
WIRE_OUT_MARGIN = 0.1e-3


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _unit2(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape not in ((2,), (3,)) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 2- or 3-vector, got {v!r}")
    if v.shape == (3,) and v[2] != 0.0:
        raise ValueError(f"{name} must lie in the image plane (z = 0) of the planar model, got {v!r}")
    n = float(np.hypot(v[0], v[1]))
    if n == 0.0:
        raise ValueError(f"{name} must not be zero")
    return v[:2] / n


def _point2(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape not in ((2,), (3,)) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 2- or 3-vector [m], got {v!r}")
    return v[:2].copy()


def _positive(doc: Mapping, key: str, where: str, default=None, allow_zero: bool = False) -> float:
    value = doc.get(key, default)
    if value is None:
        raise ValueError(f"{where}.{key} is required")
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        raise ValueError(f"{where}.{key} must be finite and {'>=' if allow_zero else '>'} 0, got {value!r}")
    return value


@dataclass(frozen=True)
class Scene:
    """Tissue scene in frame W (SI units); see scene.yaml for the meaning of each field."""

    surface_point: np.ndarray
    surface_normal: np.ndarray
    friction: float  # Coulomb coefficient mu between wire tip and tissue surface
    puncture_force: float  # [N]
    vessel_entry: np.ndarray  # [m], frame W, on the surface
    vessel_direction: np.ndarray  # x_T, unit, frame W
    vessel_diameter: float  # [m]
    vessel_depth: float  # [m] axis below the surface (renderer)
    vessel_friction: float  # v_f [N s/m^2] of seed 004
    bore_clearance: float  # [m] angle-tube bore minus inner-pair outer diameter
    deficit_gain: float  # g in [0, 1]
    stent_length: float  # [m]
    stent_initial_position: float  # [m] from A along the wire
    stent_target_depth: float = math.nan  # [m] delivery target: proximal end this far from H along x_T
    stent_target_tolerance: float = math.nan  # [m] accepted |depth - target|
    blockage_depth: float = math.nan  # [m] an obstacle in the channel this far from H along x_T (nan: none)
    blockage_stiffness: float = BLOCKAGE_STIFFNESS  # [N/m] its penalty stiffness against the wire's tip
    model: str = "elastica"  # the world's mechanics: "elastica" (World) or "rod" (ctr_sim.rod_world.RodWorld)
    rod: object = None  # the rod world's parameters (ctr_sim.rod_world.RodParams; None: its defaults)

    @classmethod
    def from_dict(cls, doc: Mapping, source: str = "scene") -> "Scene":
        if not isinstance(doc, Mapping):
            raise ValueError(f"{source}: top level must be a mapping")
        parts = {}
        for key in ("surface", "vessel", "puncture", "bore", "stent"):
            part = doc.get(key)
            if not isinstance(part, Mapping):
                raise ValueError(f"{source}: section '{key}' missing or not a mapping")
            parts[key] = part
        s, v, p, b, st = (parts[k] for k in ("surface", "vessel", "puncture", "bore", "stent"))
        clearance = float(b.get("inner_diameter", 0.0)) - float(b.get("inner_pair_diameter", 0.0))
        if not math.isfinite(clearance) or clearance < 0.0:
            raise ValueError(f"{source}: bore.inner_diameter must be >= bore.inner_pair_diameter")
        gain = float(b.get("deficit_gain", 0.0))
        if not 0.0 <= gain <= 1.0:
            raise ValueError(f"{source}: bore.deficit_gain must be in [0, 1], got {gain!r}")
        model = str(doc.get("model", "elastica"))
        if model not in MODELS:
            raise ValueError(f"{source}: model must be one of {MODELS}, got {model!r}")
        from ctr_sim.rod_world import RodParams   # here: rod_world builds on this module
        try:
            rod = RodParams.from_dict(doc.get("rod"))
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
        return cls(model=model, rod=rod,
                   surface_point=_point2(s.get("point"), f"{source}: surface.point"),
                   surface_normal=_unit2(s.get("normal"), f"{source}: surface.normal"),
                   friction=_positive(s, "friction", f"{source}: surface", allow_zero=True),
                   puncture_force=_positive(p, "force_threshold", f"{source}: puncture"),
                   vessel_entry=_point2(v.get("entry"), f"{source}: vessel.entry"),
                   vessel_direction=_unit2(v.get("direction"), f"{source}: vessel.direction"),
                   vessel_diameter=_positive(v, "diameter", f"{source}: vessel"),
                   vessel_depth=_positive(v, "depth", f"{source}: vessel", allow_zero=True),
                   vessel_friction=_positive(v, "friction_coefficient", f"{source}: vessel", 0.0, True),
                   bore_clearance=clearance, deficit_gain=gain,
                   stent_length=_positive(st, "length", f"{source}: stent"),
                   stent_initial_position=_positive(st, "initial_position", f"{source}: stent", allow_zero=True),
                   stent_target_depth=_positive(st, "target_depth", f"{source}: stent", allow_zero=True)
                   if "target_depth" in st else math.nan,
                   stent_target_tolerance=_positive(st, "target_tolerance", f"{source}: stent", allow_zero=True)
                   if "target_tolerance" in st else math.nan,
                   blockage_depth=_positive(v, "blockage_depth", f"{source}: vessel", allow_zero=True)
                   if v.get("blockage_depth") is not None else math.nan,
                   blockage_stiffness=_positive(v, "blockage_stiffness", f"{source}: vessel", BLOCKAGE_STIFFNESS))

    @classmethod
    def from_yaml(cls, path: str) -> "Scene":
        """The scene of a scene YAML file (an overlay resolved, scene_document)."""
        return cls.from_dict(scene_document(path), source=str(path))

    def operator_conditions(self, stent_depth: float | None, wire_depth: float | None = None) -> dict[str, bool]:
        """What the scripted operator judges from the image (ctr_sim.joystick_script.CONDITIONS), given the
        stent's depth [m] in the vessel (World.stent_depth; nan: not in it) and the wire tip's depth [m] in the
        hole (World.wire_depth; nan: never punctured); None: not known, and that condition is left out (a segment
        waiting for it plays as written).
        - stent_at_target: the proximal end is at most half the accepted tolerance short of stent.target_depth
          (an operator stops pushing there rather than risk overshooting; the pusher's range can also end first,
          when the angle tube is far out).  Left out when the scene sets no target.
        - wire_out_of_vessel: the wire's tip is out of the hole the poke punctured by at least WIRE_OUT_MARGIN,
          a gap the operator sees (or no hole was ever punctured): the stage may then rise without dragging the
          wire through the tissue.
        - wire_in_vessel: the poke has punctured the wall and the wire's tip is through the hole (depth > 0): the
          operator sees the tip inside the vessel and stops the poke (a stiffer wall takes a longer poke)."""
        out = {}
        if stent_depth is not None and math.isfinite(self.stent_target_depth):
            tol = self.stent_target_tolerance if math.isfinite(self.stent_target_tolerance) else 0.0
            reached = self.stent_target_depth - 0.5 * tol
            out["stent_at_target"] = bool(math.isfinite(stent_depth) and stent_depth >= reached)
        if wire_depth is not None:
            out["wire_out_of_vessel"] = bool(math.isnan(wire_depth) or wire_depth <= -WIRE_OUT_MARGIN)
            out["wire_in_vessel"] = bool(math.isfinite(wire_depth) and wire_depth > 0.0)
        return out


def _checked_joints(true_joints: Mapping[str, float]) -> dict:
    """The six TRUE joint positions [m] as floats (ValueError when one is missing or not finite, guide_wire <= 0 or
    angle_tube below -ANGLE_TUBE_UNDERSHOOT); angle_tube at least 0 (a position loop's undershoot at the limit: the
    tube is in)."""
    q = {}
    for name in JOINT_NAMES:
        if name not in true_joints:
            raise ValueError(f"true_joints: missing {name!r}")
        q[name] = float(true_joints[name])
        if not math.isfinite(q[name]):
            raise ValueError(f"true_joints[{name!r}] is not finite")
    if q["guide_wire"] <= 0.0 or q["angle_tube"] < -ANGLE_TUBE_UNDERSHOOT:
        raise ValueError(f"true_joints: guide_wire must be > 0 and angle_tube >= -{ANGLE_TUBE_UNDERSHOOT} m")
    q["angle_tube"] = max(q["angle_tube"], 0.0)
    return q


@dataclass
class WorldState:
    """Ground truth of one update.  Points and vectors in frame O [m, N], angles [rad] from x_O."""

    exit_angle: float  # theta_L1 as the wire leaves A (deficit included)
    tip_angle: float  # theta_L2, wire tangent at the tip
    exit: np.ndarray  # A [m]
    tip: np.ndarray  # B [m]
    tip_force: np.ndarray  # [N] on the wire, frame O (at H when punctured)
    in_contact: bool
    punctured: bool
    stent_position: float  # sigma [m] from A along the wire
    stent_on_wire: bool
    stent_in_vessel: bool
    stent_point: np.ndarray  # the stent's proximal end [m], frame O
    centerline: np.ndarray  # (N, 2) wire A -> B [m]
    angle_tube_centerline: np.ndarray  # (M, 2) O -> A [m]
    origin_in_world: np.ndarray  # frame O's origin in W (the true stage position) [m]
    normal_force: float = 0.0  # N [N] along the surface normal (contact)
    friction_force: float = 0.0  # T [N] along the surface tangent (contact)
    slipping: bool = False
    hole: np.ndarray | None = None  # puncture point H, frame O
    blockage_force: float = 0.0  # [N] >= 0, the channel blockage's load on the tip, along -x_T (in tip_force too)
    load: tuple = (0.0, 0.0)  # (P, n) of the beam model in the clamp frame at A
    beam_length: float = 0.0  # loaded beam length (l_II, or s_H when punctured) [m]
    mode: str = FREE
    extra: dict = field(default_factory=dict)

    @property
    def feed_load(self) -> float:
        """The wire's axial load on its feed actuator [N]: the component of tip_force along the wire's tangent at A,
        F . (cos theta_L1, sin theta_L1), positive along the feed (out of the tube), so a load that resists the
        feed is negative.  The angle tube holds the wire across its axis and the guide-wire actuator along it
        (no friction in the tube), so the actuator's carriage carries the clamp reaction's axial part; in the beam
        model's clamp frame at A (load (P, n), F = P (-n, 1)) it is -P n.  Not in the seeds: their force sensing
        has no actuator effort."""
        return float(self.tip_force[0] * math.cos(self.exit_angle) + self.tip_force[1] * math.sin(self.exit_angle))


class World:
    """World(robot, scene): robot has ``angle_tube_radius`` [m] and ``wire_EI`` [N m^2] (ctr_kinematics.
    stent_robot.StentRobot per docs/architecture.md); scene is a Scene or a path to scene.yaml."""

    def __init__(self, robot, scene, centerline_points: int = 60) -> None:
        self.r = float(robot.angle_tube_radius)
        self.EI = float(robot.wire_EI)
        if not (math.isfinite(self.r) and self.r > 0 and math.isfinite(self.EI) and self.EI > 0):
            raise ValueError("robot.angle_tube_radius and robot.wire_EI must be finite and > 0")
        self.scene = scene if isinstance(scene, Scene) else Scene.from_yaml(scene)
        self.n_points = int(centerline_points)
        self.max_tilt = math.acos(1.0 - min(self.scene.bore_clearance / self.r, 1.0))
        self.mode = FREE
        self._anchor = None  # contact anchor, frame W
        self._hole = None  # puncture point, frame W
        self._load = np.zeros(2)  # last (P, n)
        self._contact_force = None  # last contact force, frame O
        self._s_hole = None
        self._stent_u = self.scene.stent_initial_position  # sigma - l_II, set at the first update
        self._stent_u_set = False
        self._stent_in_vessel = None  # distance from H along x_T
        self._last_in = None  # (t, l_in)
        self._stent_w = None  # deployed stent's proximal end, frame W
        self._stent_released = False  # the wire left the hole after delivery: the stent is off the wire for good
        self._hole_theta = 0.0  # last in-vessel relative tip angle at H (warm start)
        self._last_hole = None  # the latest puncture point, frame W, kept after the tip has left it (wire_depth)
        self._wire_depth = math.nan

    @property
    def stent_depth(self) -> float:
        """Depth [m] of the stent's proximal end in the vessel: its distance from the hole H along x_T (nan while
        it has not passed the hole)."""
        return math.nan if self._stent_in_vessel is None else float(self._stent_in_vessel)

    @property
    def wire_depth(self) -> float:
        """Depth [m] of the wire's tip in the hole H the poke punctured, as of the latest update: while the wire is
        through it, the inserted length beyond H (> 0; the tip lies that far from H along x_T); once the tip has
        come back out, minus the tip's distance from H (<= 0); nan before any puncture."""
        return self._wire_depth

    def operator_conditions(self) -> dict[str, bool]:
        """The scripted operator's conditions (Scene.operator_conditions) of the latest update's stent and wire."""
        return self.scene.operator_conditions(self.stent_depth, self.wire_depth)

    @property
    def stent_delivered(self) -> bool:
        """The procedure's goal (seed 000 Fig. 5 (e)-(f)): the stent lies in the vessel at the scene's target
        depth (|depth - stent.target_depth| <= stent.target_tolerance) and the wire has been withdrawn from the
        hole, leaving it behind.  False when the scene sets no target."""
        d = self.stent_depth
        sc = self.scene
        return bool(self._stent_released and math.isfinite(d)
                    and abs(d - sc.stent_target_depth) <= sc.stent_target_tolerance)

    @staticmethod
    def _point_along(centerline: np.ndarray, sigma: float) -> np.ndarray:
        """The point at arc length sigma [m] along a polyline from its first point (straight on beyond its end)."""
        seg = np.hypot(*np.diff(centerline, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        if sigma <= s[-1]:
            return np.array([np.interp(sigma, s, centerline[:, 0]), np.interp(sigma, s, centerline[:, 1])])
        d = (centerline[-1] - centerline[-2]) / max(seg[-1], 1e-300)
        return centerline[-1] + (sigma - s[-1]) * d

    # ------------------------------------------------------------------ geometry
    def exit_angle_deficit(self, theta1: float) -> float:
        """g * min(acos(1 - c / r_I), theta_L1) [rad] (module docstring)."""
        return self.scene.deficit_gain * min(self.max_tilt, max(theta1, 0.0))

    def _beam(self, length: float, P: float, n: float):
        return cantilever_from_load(length, self.EI, P, n)

    @staticmethod
    def _load_from_force(force_clamp: np.ndarray) -> tuple[float, float]:
        P = float(force_clamp[1])
        n = -float(force_clamp[0]) / P if P != 0.0 else 0.0
        return P, n

    # ------------------------------------------------------------------ main entry
    def update(self, true_joints: Mapping[str, float], t: float | None = None) -> WorldState:
        """Advance the world to the TRUE joint positions [m] (names of docs/architecture.md); t [s] optional (used only
        for the insertion speed of the seed 004 friction).  Raises ValueError on missing/non-finite joints and
        RuntimeError if the equilibrium cannot be found (reported, never silently wrong)."""
        q = _checked_joints(true_joints)
        origin = np.array([q["stage_x"], q["stage_y"], q["stage_z"]])
        to_o = lambda p_w: p_w - origin[:2]  # noqa: E731  (frame W -> frame O, axes parallel)
        l1, l2, ls = q["angle_tube"], q["guide_wire"], q["stent_pusher"]
        th1 = l1 / self.r
        A = self.r * np.array([math.sin(th1), 1.0 - math.cos(th1)])
        th_e = th1 - self.exit_angle_deficit(th1)
        R = _rot(th_e)
        state = dict(normal=0.0, friction=0.0, slipping=False, force=np.zeros(2), beam_length=l2)
        beam = self._equilibrium(A, R, th_e, l2, origin, to_o, t, state)
        wire = self._wire(beam, A, R, th_e, l2, to_o)
        centerline, tip, tip_angle, force_o, hole_o = wire
        P, n = beam.P, beam.n
        self._load = np.array([P, n])
        sigma, on_wire, stent_point = self._stent(l1, l2, ls, beam, centerline, to_o)
        if self.mode == PUNCTURED:
            self._wire_depth = float(l2 - beam.length)
        elif self._last_hole is not None:
            self._wire_depth = -float(np.hypot(*(tip + origin[:2] - self._last_hole)))
        phi = np.linspace(0.0, th1, max(2, self.n_points // 3))
        tube = self.r * np.column_stack([np.sin(phi), 1.0 - np.cos(phi)])
        return WorldState(exit_angle=th_e, tip_angle=tip_angle, exit=A, tip=tip, tip_force=force_o,
                          in_contact=self.mode != FREE, punctured=self.mode == PUNCTURED,
                          stent_position=float(sigma), stent_on_wire=bool(on_wire),
                          stent_in_vessel=self._stent_in_vessel is not None, stent_point=stent_point,
                          centerline=centerline,
                          angle_tube_centerline=tube, origin_in_world=origin, normal_force=state["normal"],
                          friction_force=state["friction"], slipping=state["slipping"], hole=hole_o,
                          load=(float(P), float(n)), beam_length=float(beam.length), mode=self.mode,
                          blockage_force=self.blockage_load(l2 - beam.length) if self.mode == PUNCTURED else 0.0)

    def _equilibrium(self, A, R, th_e, l2, origin, to_o, t, state):
        """The loaded cantilever from the exit A (frame O, its tangent turned by R = rot(th_e)) for the wire's free
        length l2 [m], with the mode's transitions: PUNCTURED while the tip stays in the hole (out of it: FREE, a
        delivered stent stays behind), CONTACT (the anchored tip, seed 004 friction; ``state`` gets its loads),
        FREE until the free tip would be inside the tissue (touch-down: frictionless, a load along the normal puts
        it on the surface), and the puncture when the normal load reaches the scene's puncture force with the
        anchor within the vessel's diameter."""
        sc = self.scene
        surf_p, nrm = to_o(sc.surface_point), sc.surface_normal
        tan = np.array([-nrm[1], nrm[0]])
        beam = None
        if self.mode == PUNCTURED:
            beam = self._solve_punctured(A, R, th_e, l2, to_o(self._hole), t)
            if beam is None:  # the tip came back out of the hole; a delivered stent stays behind for good
                self.mode, self._hole, self._last_in = FREE, None, None
                self._stent_released = self._stent_in_vessel is not None
        if self.mode == CONTACT:
            beam = self._solve_contact(A, R, th_e, l2, surf_p, nrm, tan, to_o, state)
        if self.mode == FREE:
            beam = solve_cantilever(l2, self.EI, 0.0, 0.0)
            tip = A + R @ beam.tip
            if (tip - surf_p) @ nrm < 0.0:  # the free tip would be inside the tissue: touch down
                # first contact point: the tip pushed back onto the surface by a load along the normal (the
                # touch-down is frictionless: the tangential load builds up only once the tip is anchored)
                lam = self._on_surface(nrm, A, R, l2, surf_p, nrm, 3.0 * self.EI / l2**2)
                self._anchor = self._tip_of_force(lam * nrm, A, R, l2)[0] + origin[:2]
                self._contact_force = lam * nrm
                self.mode = CONTACT
                beam = self._solve_contact(A, R, th_e, l2, surf_p, nrm, tan, to_o, state)
                if beam is None:  # touched with a pulling load: stays free
                    beam = solve_cantilever(l2, self.EI, 0.0, 0.0)
        if self.mode == CONTACT and state["normal"] >= sc.puncture_force:
            anchor_o = to_o(self._anchor)
            if abs((anchor_o - to_o(sc.vessel_entry)) @ tan) <= 0.5 * sc.vessel_diameter:
                self.mode = PUNCTURED
                self._hole = self._anchor.copy()
                self._last_hole = self._hole.copy()
                self._hole_theta = float(beam.tip_angle)
                self._s_hole = l2
                self._last_in = (t, 0.0)
        return beam

    def _wire(self, beam, A, R, th_e, l2, to_o) -> tuple:
        """(centerline (N, 2), tip [m], tip angle [rad], tip force [N], hole or None), frame O: the cantilever's
        shape from A, and when PUNCTURED the inserted part straight along the vessel (x_T) from the hole, the tip
        at its end; the force F = P (-n, 1) turned into frame O."""
        sc = self.scene
        s = np.linspace(0.0, beam.length, self.n_points)
        _, bx, by = beam.shape(s)
        outer = A + (R @ np.vstack([bx, by])).T
        P, n = beam.P, beam.n
        force_o = R @ (P * np.array([-n, 1.0])) if P != 0.0 else np.zeros(2)
        hole_o = None
        if self.mode == PUNCTURED:
            hole_o = to_o(self._hole)
            x_t = sc.vessel_direction
            l_in = l2 - beam.length
            tip = hole_o + l_in * x_t
            tip_angle = math.atan2(x_t[1], x_t[0])
            k = max(2, int(round(self.n_points * l_in / l2)))
            inner = hole_o + np.outer(np.linspace(0.0, l_in, k)[1:], x_t)
            centerline = np.vstack([outer, inner])
        else:
            tip = outer[-1].copy()
            tip_angle = th_e + beam.tip_angle
            centerline = outer
        return centerline, tip, tip_angle, force_o, hole_o

    def _stent(self, l1, l2, ls, beam, centerline, to_o) -> tuple:
        """(sigma [m], on the wire, the stent's point in frame O): the stent's arc length sigma along the wire,
        pushed by the pusher (ls - l1) and carried with the wire otherwise; once in the vessel (PUNCTURED and past
        the hole) it stays there, along x_T from the hole.  Off the wire sigma is reported as at least l_II
        ("sigma >= l_II: it has left the wire")."""
        sc = self.scene
        pusher = ls - l1
        if not self._stent_u_set:
            self._stent_u, self._stent_u_set = sc.stent_initial_position - l2, True
        if self._stent_in_vessel is not None and self.mode == PUNCTURED and not self._stent_released:
            sigma = beam.length + self._stent_in_vessel
        elif self._stent_in_vessel is not None:  # deployed, wire out of the hole: the stent stays in the vessel
            sigma = None
        else:
            sigma = l2 + self._stent_u
        if sigma is not None:
            sigma = max(sigma, pusher)
            if self.mode == PUNCTURED and sigma >= beam.length and not self._stent_released:
                self._stent_in_vessel = sigma - beam.length
            if self._stent_in_vessel is None:
                self._stent_u = sigma - l2
        if self._stent_in_vessel is not None:
            if self.mode == PUNCTURED and not self._stent_released:
                self._stent_w = self._hole + self._stent_in_vessel * sc.vessel_direction
            stent_point = to_o(self._stent_w)
        else:
            stent_point = self._point_along(centerline, sigma)
        if sigma is None:  # off the wire: report at least l_II ("sigma >= l_II: it has left the wire")
            sigma = l2
            on_wire = False
        else:
            on_wire = sigma < l2
        return sigma, on_wire, stent_point

    # ------------------------------------------------------------------ contact
    def _on_surface(self, direction, A, R, L, surf_p, nrm, scale):
        """Magnitude lam [N] of a tip load lam * direction (frame O) that puts the tip on the surface (brentq)."""
        def gap(lam):
            tip, _ = self._tip_of_force(lam * direction, A, R, L)
            return np.nan if tip is None else float((tip - surf_p) @ nrm)

        hi = scale * 1e-3
        while not gap(hi) > 0.0:
            if not math.isfinite(gap(hi)) or hi > 1e3 * scale:
                raise RuntimeError("contact equilibrium not found: the load leaves the beam model's domain "
                                   f"before the tip reaches the surface (lambda = {hi:.3g} N)")
            hi *= 2.0
        return brentq(gap, 0.0, hi, xtol=1e-16, rtol=1e-14, maxiter=200)

    def _tip_of_force(self, force_o, A, R, length):
        """Tip load in frame O [N] -> (tip in frame O, beam); (None, None) outside the beam model's domain."""
        P, n = self._load_from_force(R.T @ np.asarray(force_o, dtype=float))
        try:
            beam = self._beam(length, P, n)
        except (ValueError, ArithmeticError):  # outside the beam model (ZeroDivisionError seen for |n| huge)
            return None, None
        return A + R @ beam.tip, beam

    def _solve_contact(self, A, R, th_e, l2, surf_p, nrm, tan, to_o, state):
        """Stick, else slip, else lift-off (mode becomes FREE, returns None); fills state; returns the beam.

        Stick: F (frame O, 2 unknowns) such that the tip is at the anchor; accepted if N > 0 and |T| <= mu N.
        Slip (also when no sticking equilibrium exists, e.g. a load along the wire, which the inextensible
        unbuckled beam cannot take): F = lam (n + sgn mu t), lam > 0 on the friction cone's edge, found by
        brentq such that the tip lies on the surface; sgn is the sign of the sticking T or, without one, the
        sign opposing the tip's tangential push direction."""
        sc, L = self.scene, l2
        anchor = to_o(self._anchor)
        scale = 3.0 * self.EI / L**2  # [N] load for a tip deflection of about L (linear-cantilever estimate)
        if self._contact_force is not None:
            f0 = self._contact_force
        else:  # linear cantilever: tip deflection d_y = P L^3 / (3 EI) in the clamp frame
            d = R.T @ (anchor - A) - np.array([L, 0.0])
            f0 = R @ np.array([0.0, 3.0 * self.EI * d[1] / L**3])

        def stick(f):
            tip, _ = self._tip_of_force(f * scale, A, R, L)
            return np.full(2, 10.0) if tip is None else (tip - anchor) / L

        sign = None
        sol = root(stick, f0 / scale, method="hybr", options={"xtol": 1e-15, "maxfev": 400})
        if np.max(np.abs(stick(sol.x))) < 1e-11:
            force = sol.x * scale
            N, T = float(force @ nrm), float(force @ tan)
            if N > 0.0 and abs(T) <= sc.friction * N:
                tip, beam = self._tip_of_force(force, A, R, L)
                self._contact_force = force
                state.update(normal=N, friction=T, force=force)
                return beam
            if N > 0.0:
                sign = math.copysign(1.0, T)
        free_tip = A + R @ np.array([L, 0.0])
        if (free_tip - surf_p) @ nrm >= 0.0:  # the unloaded wire no longer reaches the tissue
            self.mode, self._anchor, self._contact_force = FREE, None, None
            return None
        signs = [sign] if sign is not None else [1.0, -1.0]
        found = []
        for sg in signs:  # kinetic friction opposes the slip: (tip - anchor) . t must have the sign opposite to T
            direction = nrm + sg * sc.friction * tan
            try:
                lam = self._on_surface(direction, A, R, L, surf_p, nrm, scale)
            except RuntimeError:
                continue
            tip, _ = self._tip_of_force(lam * direction, A, R, L)
            if sg * ((tip - anchor) @ tan) <= 0.0:
                found.append((lam, direction))
        if not found:
            raise RuntimeError("contact equilibrium not found: no sticking load and no consistent slip direction")
        lam, direction = found[0]
        force = lam * direction
        tip, beam = self._tip_of_force(force, A, R, L)
        self._anchor = self._anchor + (tip - anchor)
        self._contact_force = force
        state.update(normal=float(force @ nrm), friction=float(force @ tan), force=force, slipping=True)
        return beam

    # ------------------------------------------------------------------ in the vessel
    def blockage_load(self, inserted_length: float) -> float:
        """The channel blockage's load [N] (>= 0, on the wire's tip along -x_T) for a wire ``inserted_length`` [m]
        beyond the hole H along x_T: k_b max(l_in - d_b, 0), k_b = scene.blockage_stiffness [N/m], d_b =
        scene.blockage_depth [m] (module docstring); 0 without a blockage."""
        d = self.scene.blockage_depth
        if not math.isfinite(d):
            return 0.0
        return self.scene.blockage_stiffness * max(float(inserted_length) - d, 0.0)

    def _solve_punctured(self, A, R, th_e, l2, hole, t):
        sc = self.scene
        l_in_prev = self._last_in[1] if self._last_in else 0.0
        v = 0.0
        if t is not None and self._last_in and self._last_in[0] is not None and t > self._last_in[0]:
            v = (max(l2 - (self._s_hole or l2), 0.0) - l_in_prev) / (t - self._last_in[0])
        s0 = self._s_hole or float(np.hypot(*(hole - A)))
        if s0 > l2 * 1.5 and np.hypot(*(hole - A)) > l2:
            return None
        scale = 3.0 * self.EI / s0**2
        # the clamp rotation R = [[c, -s], [s, c]] and the points as floats: the root search evaluates the
        # equations ~20 times per update, where numpy's per-call overhead on 2-vectors was most of their cost
        c, sn = float(R[0, 0]), float(R[1, 0])
        a0, a1 = float(A[0]), float(A[1])
        h0, h1 = float(hole[0]), float(hole[1])
        evaluated = {}   # x.tobytes() -> (residuals, beam) of this update's evaluations

        def equations(x):
            # unknowns (theta_L, psi = atan n, s_H): the closed-form solve_cantilever (no inner root search, ~7x
            # cheaper than parametrising by the load); P follows from eq. A9.  psi, not n: a load along the wire
            # (a blocked tip pushing back) has |n| in the thousands, which the root search cannot scale
            key = x.tobytes()
            if key in evaluated:
                return evaluated[key]
            th, n, s_h = float(x[0]), math.tan(float(x[1])), float(x[2])
            out = None, None
            if 0.0 < s_h and abs(th) < math.pi and abs(float(x[1])) < 0.5 * math.pi:
                try:
                    beam = solve_cantilever(s_h, self.EI, th, n)
                except (ValueError, ArithmeticError):
                    beam = None
                if beam is not None:
                    ta, tb = beam.tip.tolist()
                    fa, fb = beam.P * -n, beam.P * 1.0   # the load P (-n, 1), clamp frame, then frame O
                    f0, f1 = c * fa - sn * fb, sn * fa + c * fb
                    ca, cb = math.cos(th), math.sin(th)   # the tip tangent, clamp frame, then frame O
                    t0, t1 = c * ca - sn * cb, sn * ca + c * cb
                    f_axial = -sc.vessel_friction * v * max(l2 - s_h, 0.0) - self.blockage_load(l2 - s_h)
                    out = np.array([(a0 + (c * ta - sn * tb) - h0) / s0, (a1 + (sn * ta + c * tb) - h1) / s0,
                                    (f0 * t0 + f1 * t1 - f_axial) / scale]), beam
            evaluated[key] = out
            return out

        def fun(x):
            r, _ = equations(x)
            return np.full(3, 10.0) if r is None else r

        x0 = np.array([self._hole_theta, math.atan(self._load[1]), s0])
        best = None
        # the previous solution first; then straight-ish wires; then loads all but along the wire (a tip pushed
        # back by the blockage: psi near +-pi/2, where the previous solution can lie outside hybr's basin)
        guesses = (x0, np.array([0.1, 0.0, s0]), np.array([-0.1, 0.0, s0]),
                   np.array([x0[0], 1.45, s0]), np.array([x0[0], -1.45, s0]),
                   np.array([x0[0], x0[1], 0.98 * s0]), np.array([x0[0], x0[1], 1.02 * s0]))
        for guess in guesses:
            sol = root(fun, guess, method="hybr", options={"xtol": 1e-14, "maxfev": 600})
            r, beam = equations(sol.x)
            res = np.inf if r is None else float(np.max(np.abs(r)))
            if best is None or res < best[1]:
                best = (sol.x, res, beam)
            if res < 1e-11:
                break
        x, res, beam = best
        if res > 1e-9:
            raise RuntimeError(f"in-vessel equilibrium not found: residual {res:.3g}")
        if x[2] >= l2:  # the tip is back at (or out of) the hole
            return None
        self._s_hole = float(x[2])
        self._hole_theta = float(x[0])
        self._last_in = (t, l2 - self._s_hole)
        return beam


def make_world(robot, scene, centerline_points: int = 60):
    """The world of ``scene`` (a Scene or a scene YAML path): World for ``model: elastica``, ctr_sim.rod_world.
    RodWorld for ``model: rod``; the same interface either way."""
    sc = scene if isinstance(scene, Scene) else Scene.from_yaml(scene)
    if sc.model == "rod":
        from ctr_sim.rod_world import RodWorld
        return RodWorld(robot, sc, centerline_points)
    return World(robot, sc, centerline_points)


def default_scene_path() -> str:
    """ctr_sim's config/scene.yaml (ctr_common.config.config_file): the tissue scene on the physics World, the
    elastica the estimators also fit (the base of the other scenes)."""
    return config_file("ctr_sim", "scene.yaml")


def default_world_scene_path() -> str:
    """ctr_sim's config/scene_rod.yaml: the scene that the demo, the closed-loop harness and the microscope node
    run when given none, the same tissue on the independent world (ctr_sim.rod_world), whose mechanics the
    estimators do not share; scene_elastica.yaml is the same on World."""
    return config_file("ctr_sim", "scene_rod.yaml")


def _merge(base: Mapping, over: Mapping) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, Mapping) and isinstance(out.get(key), Mapping) \
            else value
    return out


def scene_document(path: str, _seen: tuple = ()) -> dict:
    """The document of a scene YAML file with its overlay resolved: a top-level ``base: <file>`` (relative to the
    file's folder) is that scene's document with this file's mappings merged into it key by key (a value that is
    not a mapping replaces the base's).  ValueError for a missing or cyclic base or a top level that is no
    mapping."""
    path = os.path.abspath(str(path))
    if path in _seen:
        raise ValueError(f"{path}: scene overlay cycle through {' -> '.join(_seen)}")
    doc = load_yaml(path)
    if not isinstance(doc, Mapping):
        raise ValueError(f"{path}: top level must be a mapping")
    base = doc.get("base")
    if base is None:
        return dict(doc)
    base_path = os.path.join(os.path.dirname(path), str(base))
    if not os.path.isfile(base_path):
        raise ValueError(f"{path}: base scene {base_path} does not exist")
    over = {k: v for k, v in doc.items() if k != "base"}
    return _merge(scene_document(base_path, _seen + (path,)), over)
