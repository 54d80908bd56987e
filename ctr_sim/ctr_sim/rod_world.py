"""The simulator's independent world (scene ``model: rod``): the wire and its contacts on the discretised rod of
ctr_sim.rod, with effects the estimators do not model.

Pure module (numpy/scipy, no rclpy).  RodWorld has World's interface (ctr_sim.world: update(true_joints, t) ->
WorldState, stent_depth, wire_depth, operator_conditions, stent_delivered) and keeps its procedure (the puncture
threshold, the stent riding on the wire and staying in the vessel, the tip leaving the hole), but none of its
mechanics: vision and force sensing fit the closed-form elastica that World also simulates with, which hides how
they behave when the world differs from their model.  Here:

* The inner tube pair (stent pusher with the wire in it) is a rod of stiffness ``rod.inner_pair_EI`` clamped at the
  support tube's tip O along x_O, running the angle tube's bore (arc of radius r_I, length l_I) with the bore's
  diametral clearance c (scene ``bore``): its nodes keep within c/2 of the bore's centreline (penalty).  The stiff
  pair leans against the bore's outer wall and leaves it short of the tube's angle l_I / r_I: the exit-angle bias
  of seed 000 Sec. 6.1 (Fig. 17 (e)) comes out of the mechanics, not from a gain.  No bore friction.
* The wire beyond the bore (its free length l_II) has EI (1 + ``rod.stiffness_error``) and a stress-free curvature
  ``rod.precurvature`` [1/m]; its weight (``rod.wire_density`` x its section x ``rod.gravity``, frame W) loads it.
* Tissue: the surface is a half-plane that every wire node is kept out of (penalty ``rod.contact_stiffness``), not
  only the tip; a node in contact carries Coulomb friction (coefficient ``surface.friction``) as an elastic-plastic
  anchor (stick spring ``rod.friction_stiffness`` up to mu N, then slip, the anchor following).
* Puncture: when the tip node's normal load reaches ``puncture.force_threshold`` within half a vessel diameter of
  the entry, the tip's point on the surface becomes the hole H.  The hole holds one material point of the wire
  (a pin, penalty), which slides through it when the load along the wire exceeds ``rod.hole_friction`` times the
  load across it.  Beyond the hole the wire lies in the channel: a strip under the surface along x_T of width
  ``vessel.diameter`` (its top wall the surface), where it may rest against either wall, with the viscous friction
  of seed 004 (density v_f v along the channel, eq. 5) on each inserted node and the blockage's penalty wall.
* tip_force is the resultant of every load the tissue exerts on the wire (contacts, friction, the hole, the
  channel), frame O [N]: what a sensor at the clamp would read less the wire's weight.  The estimators assume one
  force at the tip (or at H); the difference is part of what this world measures.

Frames and units as in ctr_sim.world: W the stage frame, O = W shifted by the true stage position, planar x-y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ctr_sim.rod import RodLoads, RodSpec, solve_rod
from ctr_sim.world import CONTACT, FREE, PUNCTURED, World, WorldState, _checked_joints

__all__ = ["RodParams", "RodWorld", "TISSUE_LOADS"]

# the loads the tissue exerts on the wire (WorldState.tip_force is their resultant); "bore" is the robot's own
MAX_PASSES = 12  # solves per update at most (friction's normal loads, the hole's slip)
TISSUE_LOADS = ("surface", "friction", "hole", "channel", "blockage", "channel_friction")


def _number(doc, key, default, minimum=None, where="rod"):
    value = doc.get(key, default)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"scene {where}.{key} must be a number, got {value!r}") from None
    if not math.isfinite(value) or (minimum is not None and value < minimum):
        raise ValueError(f"scene {where}.{key} must be finite{'' if minimum is None else f' and >= {minimum}'}, "
                         f"got {value!r}")
    return value


@dataclass(frozen=True)
class RodParams:
    """The rod world's own parameters (scene.yaml section ``rod``), SI units."""

    wire_segments: int = 30  # segments of the free wire
    bore_segment_length: float = 0.5e-3  # [m] the bore's mean segment (graded: 2x at O, small at A)
    inner_pair_EI: float = 4.3e-6  # [N m^2] stent pusher (NiTi, OD 0.2 / ID 0.1 mm) with the wire in it
    stiffness_error: float = 0.0  # relative error of the wire's EI against robot.yaml
    precurvature: float = 0.0  # [1/m] the wire's stress-free curvature (counter-clockwise positive)
    wire_density: float = 6450.0  # [kg/m^3] NiTi
    gravity: tuple = (0.0, -9.81)  # [m/s^2] frame W (image plane)
    contact_stiffness: float = 2.0e4  # [N/m] surface, channel walls and the hole's pin
    bore_stiffness: float = 1.0e8  # [N/m] the bore's wall against the inner pair (which presses with up to ~3 N)
    friction_stiffness: float = 2.0e4  # [N/m] the stick spring of Coulomb friction
    hole_friction: float = 0.2  # Coulomb coefficient of the wire sliding through the hole

    @classmethod
    def from_dict(cls, doc) -> "RodParams":
        doc = doc or {}
        if not hasattr(doc, "get"):
            raise ValueError("scene section 'rod' must be a mapping")
        known = set(cls.__dataclass_fields__)
        unknown = set(doc) - known
        if unknown:
            raise ValueError(f"scene rod: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
        g = doc.get("gravity", cls.gravity)
        g = np.asarray(g, dtype=float)
        if g.shape not in ((2,), (3,)) or not np.all(np.isfinite(g)) or (g.shape == (3,) and g[2] != 0.0):
            raise ValueError(f"scene rod.gravity must be a finite vector in the image plane [m/s^2], got {g!r}")
        segs = int(_number(doc, "wire_segments", cls.wire_segments, 4))
        err = _number(doc, "stiffness_error", cls.stiffness_error)
        if not -0.5 < err < 0.5:
            raise ValueError(f"scene rod.stiffness_error must be within (-0.5, 0.5), got {err!r}")
        return cls(wire_segments=segs,
                   bore_segment_length=_number(doc, "bore_segment_length", cls.bore_segment_length, 1e-5),
                   inner_pair_EI=_number(doc, "inner_pair_EI", cls.inner_pair_EI, 1e-12),
                   stiffness_error=err, precurvature=_number(doc, "precurvature", cls.precurvature),
                   wire_density=_number(doc, "wire_density", cls.wire_density, 0.0),
                   gravity=(float(g[0]), float(g[1])),
                   contact_stiffness=_number(doc, "contact_stiffness", cls.contact_stiffness, 1.0),
                   bore_stiffness=_number(doc, "bore_stiffness", cls.bore_stiffness, 1.0),
                   friction_stiffness=_number(doc, "friction_stiffness", cls.friction_stiffness, 1.0),
                   hole_friction=_number(doc, "hole_friction", cls.hole_friction, 0.0))


@dataclass
class _Anchors:
    """Friction anchors of the wire's material points in contact: ``sigma`` their distance from the tip along the
    wire [m] (<= 0), ``point`` the anchor (frame W) [m], ``normal`` the normal load [N] they carried."""

    sigma: np.ndarray = field(default_factory=lambda: np.zeros(0))
    point: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    normal: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def lookup(self, sigma: float, tol: float):
        """(anchor, normal load) of the stored material point within ``tol`` [m] of ``sigma``, else None."""
        if self.sigma.size:
            i = int(np.argmin(np.abs(self.sigma - sigma)))
            if abs(self.sigma[i] - sigma) <= tol:
                return self.point[i], float(self.normal[i])
        return None


class RodWorld(World):
    """RodWorld(robot, scene): World's interface on the discretised rod (module docstring).  robot as for World, with
    ``wire_diameter`` [m] for the wire's weight (StentRobot.from_yaml sets it); ``scene.rod`` holds the rod's
    parameters (RodParams)."""

    def __init__(self, robot, scene, centerline_points: int = 60) -> None:
        super().__init__(robot, scene, centerline_points)
        self.rp = self.scene.rod if isinstance(self.scene.rod, RodParams) else RodParams.from_dict(self.scene.rod)
        d = getattr(robot, "wire_diameter", None)
        if self.rp.wire_density > 0.0 and d is None:
            raise ValueError("RodWorld: the wire's weight (rod.wire_density > 0) needs robot.wire_diameter [m]")
        self.weight = 0.0 if d is None else \
            self.rp.wire_density * math.pi * float(d) ** 2 / 4.0 * float(np.hypot(*self.rp.gravity))
        self.gravity_dir = (np.asarray(self.rp.gravity) / np.hypot(*self.rp.gravity) if self.weight > 0.0
                            else np.array([0.0, -1.0]))
        self._phi = None  # previous solution: (bore angles, wire angles)
        self._prev = None  # previous wire: (arc from A (M,), nodes (M, 2) frame W, l2, t)
        self._anchors = _Anchors()
        self._pin_sigma = None  # material point held by the hole (distance from the tip, <= 0)
        self.last_loads = {}  # the latest update's loads: label -> (N+1, 2) nodal forces on the rod [N], frame W

    @property
    def stent_depth(self) -> float:
        """Depth [m] of the stent's proximal end in the vessel, as the scene's target states it: its distance from
        the hole H along x_T (nan while it has not passed the hole).  The wire in the channel need not run along
        x_T, so this is not the arc length beyond H that places the stent on the wire."""
        if self._stent_in_vessel is None or self._stent_w is None or self._last_hole is None:
            return math.nan
        return float((self._stent_w - self._last_hole) @ self.scene.vessel_direction)

    # ------------------------------------------------------------------ geometry
    def _spec(self, l1: float, l2: float):
        rp = self.rp
        # the bore's segments graded towards A, s_k = l_I (1 - (1 - k / nb)^2): the wire leaves along the last
        # chord, which lies h / (2 r_I) off the bore's tangent, so that chord is short (l_I / nb^2)
        nb = int(math.ceil(l1 / rp.bore_segment_length - 1e-9)) + 1 if l1 > 1e-9 else 0
        nw = rp.wire_segments
        bore = np.diff(l1 * (1.0 - (1.0 - np.arange(nb + 1) / nb) ** 2)) if nb else np.zeros(0)
        h = np.concatenate([bore, np.full(nw, l2 / nw)])
        EI = np.concatenate([np.full(nb, rp.inner_pair_EI), np.full(nw, self.EI * (1.0 + rp.stiffness_error))])
        kappa = np.concatenate([np.zeros(nb), np.full(nw, rp.precurvature)])
        if nb:  # the joint at A joins the pair to the wire: the wire's stiffness there
            EI[nb] = self.EI * (1.0 + rp.stiffness_error)
        return RodSpec(h, EI, kappa), nb

    def _warm_start(self, nb: int, nw: int, th1: float):
        """Previous angles resampled on the new segments (the bore part along the tube's arc the first time)."""
        bore = (np.linspace(0.0, th1, nb, endpoint=False) + 0.5 * th1 / max(nb, 1)) if nb else np.zeros(0)
        wire = np.full(nw, th1)
        if self._phi is not None:
            pb, pw = self._phi
            if len(pb) == nb:
                bore = pb
            elif len(pb) and nb:
                bore = np.interp((np.arange(nb) + 0.5) / nb, (np.arange(len(pb)) + 0.5) / len(pb), pb)
            wire = np.interp((np.arange(nw) + 0.5) / nw, (np.arange(len(pw)) + 0.5) / len(pw), pw)
        return np.concatenate([bore, wire])

    def _previous_material(self, s: np.ndarray, l2: float):
        """Where the wire's material now at arc ``s`` from A was at the previous update (frame W): at s - (l2 -
        l2_prev) along the previous wire (the feed moves material out of the tube); None before the first."""
        if self._prev is None:
            return None
        arc, pts, l2p, _ = self._prev
        sp = np.clip(s - (l2 - l2p), 0.0, arc[-1])
        return np.column_stack([np.interp(sp, arc, pts[:, 0]), np.interp(sp, arc, pts[:, 1])])

    # ------------------------------------------------------------------ main entry
    def update(self, true_joints, t: float | None = None) -> WorldState:
        """Advance the world to the TRUE joint positions [m]; t [s] optional (the channel's viscous friction needs
        the step's duration).  ValueError on bad joints, RuntimeError when the rod finds no equilibrium."""
        q = _checked_joints(true_joints)
        origin = np.array([q["stage_x"], q["stage_y"], q["stage_z"]])
        base = origin[:2]
        l1, l2 = q["angle_tube"], q["guide_wire"]
        spec, nb = self._spec(l1, l2)
        s_wire = spec.arc[nb:] - spec.arc[nb]
        dt = None
        if t is not None and self._prev is not None and self._prev[3] is not None and t > self._prev[3]:
            dt = t - self._prev[3]
        previous = self._previous_material(s_wire, l2)
        phi = self._warm_start(nb, len(s_wire) - 1, l1 / self.r)
        normals = None
        for _ in range(MAX_PASSES):   # friction's normal loads and the hole's slip made consistent with the shape
            loads, pin = self._loads(spec, nb, s_wire, l2, previous, dt, base, normals)
            sol = solve_rod(base, 0.0, spec, loads, phi0=phi)
            phi = sol.phi
            slid = pin is not None and self._pin_slip(sol, pin)
            now = sol.loads.get("surface", np.zeros_like(sol.nodes)) @ self.scene.surface_normal
            settled = normals is not None and np.allclose(now, normals, rtol=1e-4, atol=1e-7)
            normals = now
            if not slid and (settled or "friction" not in sol.loads):
                break
        self.last_loads = sol.loads
        slipping = self._settle_contacts(sol, nb, s_wire, l2)
        self._phi = (phi[:nb].copy(), phi[nb:].copy())
        self._prev = (s_wire, sol.nodes[nb:].copy(), l2, t)
        return self._state(sol, nb, q, origin, slipping)

    def _loads(self, spec, nb, s_wire, l2, previous, dt, base, normals=None):
        """The loads of this update's mode (RodLoads, frame W), and the hole's pin (segment j, weight w) or None.
        ``normals`` (N+1,) [N]: the surface's normal load on each node from the previous pass of this update (the
        friction limits mu N), None: the anchors' from the previous update."""
        sc, rp = self.scene, self.rp
        nrm = sc.surface_normal
        tan = np.array([-nrm[1], nrm[0]])
        loads = RodLoads(spec.n)
        if nb:  # the bore: nodes 1..nb within c/2 of the arc of radius r_I about O + (0, r_I)
            loads.add_annulus("bore", np.arange(1, nb + 1), base + np.array([0.0, self.r]), self.r,
                              0.5 * sc.bore_clearance, rp.bore_stiffness)
        if self.weight > 0.0:   # the free wire's weight (the bore carries the pair's)
            loads.add_weight(spec, self.weight, self.gravity_dir, first_segment=nb)
        wire_nodes = np.arange(nb + 1, spec.n + 1)
        pin = None
        outside = wire_nodes
        if self.mode == PUNCTURED:
            s_a = min(max(l2 + self._pin_sigma, 0.0), l2)
            h_w = s_wire[1]
            jj = min(int(s_a / h_w), len(s_wire) - 2)
            pin = (nb + jj, min(max(s_a / h_w - jj, 0.0), 1.0))
            loads.set_pin("hole", pin[0], pin[1], self._hole, rp.contact_stiffness)
            inside = wire_nodes[s_wire[1:] > s_a + 1e-12]
            outside = wire_nodes[s_wire[1:] <= s_a + 1e-12]
            x_t = sc.vessel_direction
            loads.add_box("channel", inside, self._hole, nrm, -sc.vessel_diameter, 0.0, rp.contact_stiffness)
            loads.add_box("channel", inside, self._hole, x_t, 0.0, None, rp.contact_stiffness)
            if math.isfinite(sc.blockage_depth):
                loads.add_box("blockage", inside, self._hole, x_t, None, sc.blockage_depth, sc.blockage_stiffness)
            if dt is not None and previous is not None and sc.vessel_friction > 0.0:
                # seed 004 eq. 5: friction density v_f v along the channel
                loads.add_viscous("channel_friction", inside, previous[inside - nb], x_t, sc.vessel_friction * h_w / dt)
        loads.add_box("surface", outside, sc.surface_point, nrm, 0.0, None, rp.contact_stiffness)
        if sc.friction > 0.0 and self._anchors.sigma.size:
            held = [(i, self._anchors.lookup(s_wire[i - nb] - l2, 0.5 * s_wire[1])) for i in outside]
            held = [(i, a) for i, a in held if a is not None]
            if held:
                limits = [sc.friction * (a[1] if normals is None else max(float(normals[i]), 0.0)) for i, a in held]
                loads.add_friction("friction", [i for i, _ in held], [a[0] for _, a in held], tan, limits,
                                   rp.friction_stiffness)
        return loads, pin

    def _pin_slip(self, sol, pin) -> bool:
        """Slide the wire through the hole where the load along it exceeds the hole's friction: move the held
        material point by the excess over the pin's stiffness.  True when it moved (solve again)."""
        j, _ = pin
        force = sol.loads["hole"].sum(axis=0)
        seg = sol.nodes[j + 1] - sol.nodes[j]
        tangent = seg / np.hypot(*seg)
        f_t = float(force @ tangent)
        f_n = float(np.hypot(*(force - f_t * tangent)))
        excess = abs(f_t) - self.rp.hole_friction * f_n
        if excess * 1.0 / self.rp.contact_stiffness < 1e-9:
            return False
        self._pin_sigma += math.copysign(excess, f_t) / self.rp.contact_stiffness
        if self._pin_sigma > 0.0:  # the material at the hole is past the tip: the wire has left the hole
            self.mode, self._hole, self._pin_sigma = FREE, None, None
            self._stent_released = self._stent_in_vessel is not None
        return True

    def _settle_contacts(self, sol, nb, s_wire, l2) -> bool:
        """After the solve: the normal loads and friction anchors of the wire's nodes on the surface (a slipping
        node's anchor follows it to the edge of its friction cone), the contact mode, and the puncture.  True
        when the tip node slips."""
        sc, rp = self.scene, self.rp
        nrm = sc.surface_normal
        tan = np.array([-nrm[1], nrm[0]])
        load = sol.loads.get("surface", np.zeros_like(sol.nodes))
        sig, pts, nor = [], [], []
        slipping = False
        for i in range(nb + 1, sol.nodes.shape[0]):
            normal = float(load[i] @ nrm)
            if normal <= 0.0:
                continue
            sigma = s_wire[i - nb] - l2
            x = sol.nodes[i]
            held = self._anchors.lookup(sigma, 0.5 * s_wire[1])
            anchor = x.copy() if held is None else held[0].copy()
            d = float((x - anchor) @ tan)
            delta = sc.friction * normal / rp.friction_stiffness
            if abs(d) > delta:
                anchor += math.copysign(abs(d) - delta, d) * tan
                slipping = slipping or i == sol.nodes.shape[0] - 1
            sig.append(sigma)
            pts.append(anchor)
            nor.append(normal)
        self._anchors = _Anchors(np.array(sig), np.array(pts).reshape(-1, 2), np.array(nor))
        tip_normal = float(load[-1] @ nrm)
        if self.mode != PUNCTURED:
            self.mode = CONTACT if sig else FREE
            tip = sol.nodes[-1]
            along = float((tip - sc.vessel_entry) @ tan)
            if tip_normal >= sc.puncture_force and abs(along) <= 0.5 * sc.vessel_diameter:
                self.mode = PUNCTURED
                self._hole = tip - float((tip - sc.surface_point) @ nrm) * nrm
                self._last_hole = self._hole.copy()
                self._pin_sigma = 0.0
                self._anchors = _Anchors()
        return slipping

    def _state(self, sol, nb, q, origin, slipping) -> WorldState:
        """The WorldState of a solved rod (frame O)."""
        sc = self.scene
        base = origin[:2]
        l1, l2, ls = q["angle_tube"], q["guide_wire"], q["stent_pusher"]
        nrm = sc.surface_normal
        tan = np.array([-nrm[1], nrm[0]])
        wire = sol.nodes[nb:] - base
        centerline = wire   # the rod's own nodes: its chords are the model (0.7 um off a 5 mm arc at l_II / 30)
        th_e = float(0.5 * (sol.phi[nb - 1] + sol.phi[nb])) if nb else 0.0
        force = sol.resultant(TISSUE_LOADS)
        c, sn = math.cos(th_e), math.sin(th_e)
        fc = np.array([c * force[0] + sn * force[1], -sn * force[0] + c * force[1]])
        P = float(fc[1])
        n = -float(fc[0]) / P if P != 0.0 else 0.0
        s_hole = l2 if self.mode != PUNCTURED else min(max(l2 + self._pin_sigma, 0.0), l2)
        to_o = lambda p_w: p_w - base  # noqa: E731
        sigma, on_wire, stent_point = self._stent(l1, l2, ls, SimpleNamespace(length=s_hole), centerline, to_o)
        if self._stent_in_vessel is not None and self.mode == PUNCTURED and not self._stent_released:
            stent_point = self._point_along(centerline, sigma)   # on the wire, which need not run along x_T
            self._stent_w = stent_point + base
        if self.mode == PUNCTURED:
            self._wire_depth = float(l2 - s_hole)
        elif self._last_hole is not None:
            self._wire_depth = -float(np.hypot(*(wire[-1] + base - self._last_hole)))
        phi_t = np.linspace(0.0, l1 / self.r, max(2, self.n_points // 3))
        tube = self.r * np.column_stack([np.sin(phi_t), 1.0 - np.cos(phi_t)])
        blockage = sol.loads.get("blockage")
        contact = sol.resultant(("surface", "friction"))
        return WorldState(exit_angle=th_e, tip_angle=sol.tip_angle, exit=wire[0].copy(), tip=wire[-1].copy(),
                          tip_force=force, in_contact=self.mode != FREE, punctured=self.mode == PUNCTURED,
                          stent_position=float(sigma), stent_on_wire=bool(on_wire),
                          stent_in_vessel=self._stent_in_vessel is not None, stent_point=stent_point,
                          centerline=centerline, angle_tube_centerline=tube, origin_in_world=origin,
                          normal_force=float(contact @ nrm), friction_force=float(contact @ tan), slipping=slipping,
                          hole=None if self._hole is None else self._hole - base,
                          blockage_force=0.0 if blockage is None else float(np.hypot(*blockage.sum(axis=0))),
                          load=(P, float(n)), beam_length=float(s_hole), mode=self.mode)
