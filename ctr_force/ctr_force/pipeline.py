"""The force pipeline: one observation of the wire (frame O) and its free length in, the published tip-force
estimate out.  The force node runs it on every observation and ctr_sim.closed_loop runs the same object from the
same parameters (``PARAMETERS``: the node's ROS parameters, force_node.yaml, suite.yaml's ``ctr_force``), so the
harness predicts what the suite does.  No ROS here.

Per valid observation (frame O: x_O, y_O of docs/architecture.md; SI units):
  0. in the vessel (ORIENT, ADVANCE) with the angle tube's joint at the image's stamp: the clamp's angle theta_L1
     is the exit-angle track's (ExitAngleTrack: vision's, checked against what the angle tube's encoder allows
     since the last frame); a frame off the track gives no estimate;
  1. the clamp frame at A: p_A = R(-theta_L1) (p_O - A) for the tip B and the centreline, relative tip angle
     theta_L = theta_L2 - theta_L1 (ctr_force.sensing.observation_to_clamp_frame);
  2. the model, by the procedure's phase (the controller's mode) and ``through_hole``:
     - outside the vessel (IDLE, FAULT, no mode), or ``through_hole`` off / fallback: seed 000's tip-loaded
       cantilever A..B (ctr_force.sensing.estimate_force, eqs. A2-A9) under the direction prior, warm-started
       from the previous estimate;
     - in the vessel (ORIENT, ADVANCE: the tip went through the hole it punctured) with ``through_hole``
       every_frame: the cantilever A..H loaded at the hole H, the wire straight beyond it
       (ctr_force.hole_fit.estimate_force_in_vessel: one Gauss-Newton fit with the inserted length l_in among its
       parameters), l_in from the track (the last fit's l_in plus the wire fed since) and from vision's
       kinked fit (its inserted length, when it agrees with the track), ForcePipeline._inserted_prior; the
       whole-wire model when that fit is not valid;
     - the re-estimates of a fit that leaves the shape unexplained or runs n to its bound: the clamp turned
       (``free_clamp``, ctr_force.sensing.estimate_force_free_clamp), then, in the vessel, the through-hole fit
       (``through_hole`` fallback);
  3. under a prior, the posterior's |F| and direction (its Gaussian approximation as the covariance); without
     one the fit and its shape-only covariance; for the through-hole fit also l_in's share and vision's exit
     angle's (``vessel_exit_angle_std_rad``: the clamp's tangent, which the fit takes as exact, ForcePipeline.
     _clamp_covariance); rotated back to frame O: F_O = R(theta_L1 + delta) F_A.

The direction prior (``prior``): the load along the wire barely shows in the shape, so |F| is only meaningful under
a prior on its direction (docs/seeds.md).  "n_interval" (default): n_F uniform in the load angle between n_min and
n_max, the interval seed 000 Sec. 5 assumes; "contact": the friction cone about the tissue surface normal (frame
O, from the surface towards the wire); "none".  In the vessel ``prior_in_vessel`` "hole" takes the friction cone
(hole_friction) about the wire's own normal at its tip (or at H), on the side it is bent to: a hole carries a
load transverse to the wire plus friction (ctr_sim.world, "Inside the vessel").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ctr_common.inputs import Observation, wire_through_hole
from ctr_force.hole_fit import estimate_force_in_vessel
from ctr_force.sensing import NoiseStd, estimate_force, estimate_force_free_clamp, observation_to_clamp_frame

PRIORS = ("none", "n_interval", "contact")
FREE_CLAMP = ("off", "fallback", "always")
THROUGH_HOLE = ("off", "fallback", "every_frame")
BAND_Z = 1.96   # [1] two-sided 95 % band of a normal estimate, +-BAND_Z std (the band a "no contact" verdict carries)
CLAMP_STEP = math.radians(0.25)   # [rad] the clamp's turn for the through-hole fit's sensitivity to it

# name -> (default, description): the force node's ROS parameters, which the node declares and the harness reads
PARAMETERS = {
    "noise_centerline_m": (NoiseStd.centerline,
                           "std of each observed centreline point [m] (1/4 px of a 20 um/px microscope)"),
    "noise_tip_angle_rad": (NoiseStd.tip_angle, "std of the observed tip angle [rad]"),
    "noise_tip_m": (NoiseStd.tip, "std of the observed tip point [m] (1/2 px at 20 um/px)"),
    "prior": ("n_interval", "direction prior: none | n_interval | contact"),
    "n_min": (math.tan(math.radians(30)), "n_interval prior: lower bound of n_F [1]"),
    "n_max": (math.tan(math.radians(60)), "n_interval prior: upper bound of n_F [1]"),
    "surface_normal_x": (0.0, "contact prior: tissue surface normal x, frame O [1]"),
    "surface_normal_y": (-1.0, "contact prior: tissue surface normal y, frame O [1]"),
    "friction_coefficient": (0.3, "contact prior: friction coefficient of the tissue [1]"),
    "prior_nodes": (17, "quadrature nodes of the prior's posterior [count]; CPU ~ 1.5 ms per node per observation"),
    "contact_sigma": (3.0, "no contact when |F_normal| < this many std [1]"),
    "prior_in_vessel": ("", "prior in ORIENT/ADVANCE (controller/state): '' = prior, or hole (friction cone "
                            "about the wire's normal at its tip)"),
    "hole_friction": (0.1, "hole prior: friction coefficient of the hole's load [1]"),
    "free_clamp": ("off", "vision's exit angle (the clamp) as uncertain (estimate_force_free_clamp): off | fallback "
                          "(when the fit with it fixed leaves the shape unexplained or runs to n's bound; 30-50 ms "
                          "per such frame) | always"),
    "through_hole": ("off", "in ORIENT/ADVANCE, the wire loaded at the hole with its inserted part straight beyond "
                            "it (ctr_force.hole_fit.estimate_force_in_vessel, about 1-3 ms): off | fallback (when "
                            "the whole-wire fit leaves the shape unexplained or runs to n's bound) | every_frame"),
    "exit_angle_std_rad": (math.radians(1.0), "free clamp: std of vision's exit angle [rad]"),
    "vessel_exit_angle_std_rad": (math.radians(0.3), "through-hole fit: std of vision's exit angle in ORIENT/ADVANCE, "
                                                     "its share of the published covariance (0.2-0.3 deg RMS on "
                                                     "rendered frames; 0 = left out) [rad]"),
    "inserted_length_std_m": (40e-6, "through-hole fit: std of vision's inserted length, when it saw the hole [m] "
                                     "(its kinked fit: ~30 um RMS on rendered wires)"),
    "unseen_inserted_std_m": (0.2e-3, "through-hole fit: the inserted length's prior N(0, this^2) when vision saw "
                                      "no hole (the straight part too short for its kinked fit) and nothing is "
                                      "tracked [m]"),
    "track_growth": (0.1, "through-hole fit: the tracked inserted length's std grows by this fraction of the wire "
                          "fed since the last fit [1]"),
    "track_floor_m": (20e-6, "through-hole fit: the tracked inserted length's smallest std [m]"),
    "track_reset": (8, "through-hole fit: after this many frames in a row whose vision inserted length the track "
                       "contradicts, with loaded lengths L - l_in within 3 sqrt(2) inserted_length_std of each "
                       "other (one fixed hole), vision's is taken [count]"),
    "warm_start": (True, "start each fit from the previous valid estimate [bool]"),
    "exit_track_gate_rad": (0.015, "in ORIENT/ADVANCE: a frame whose exit angle lies further than this from what "
                                   "the angle tube's encoder allows since the last frame gives no estimate "
                                   "(ExitAngleTrack) [rad]; 0 = off"),
    "exit_track_gain": (0.25, "ExitAngleTrack: the share of an accepted frame's departure from the track taken [1]"),
    "exit_track_reacquire": (5, "ExitAngleTrack: after this many frames in a row off the track, departing alike "
                                "(within the gate), vision's exit angle is taken again [count]"),
}


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


@dataclass
class ForceConfig:
    """The pipeline's settings (PARAMETERS' meaning, units and defaults); EI [N m^2] the wire's bending stiffness
    (robot.yaml: E pi d^4 / 64).  ValueError names a bad field."""

    EI: float
    noise: NoiseStd = field(default_factory=NoiseStd)
    prior: str = PARAMETERS["prior"][0]
    n_min: float = PARAMETERS["n_min"][0]
    n_max: float = PARAMETERS["n_max"][0]
    surface_normal: tuple = (PARAMETERS["surface_normal_x"][0], PARAMETERS["surface_normal_y"][0])
    friction_coefficient: float = PARAMETERS["friction_coefficient"][0]
    prior_nodes: int = PARAMETERS["prior_nodes"][0]
    contact_sigma: float = PARAMETERS["contact_sigma"][0]
    prior_in_vessel: str = PARAMETERS["prior_in_vessel"][0]
    hole_friction: float = PARAMETERS["hole_friction"][0]
    free_clamp: str = PARAMETERS["free_clamp"][0]
    through_hole: str = PARAMETERS["through_hole"][0]
    exit_angle_std: float = PARAMETERS["exit_angle_std_rad"][0]
    vessel_exit_angle_std: float = PARAMETERS["vessel_exit_angle_std_rad"][0]
    warm_start: bool = PARAMETERS["warm_start"][0]
    inserted_length_std: float = PARAMETERS["inserted_length_std_m"][0]
    unseen_inserted_std: float = PARAMETERS["unseen_inserted_std_m"][0]
    track_growth: float = PARAMETERS["track_growth"][0]
    track_floor: float = PARAMETERS["track_floor_m"][0]
    track_reset: int = PARAMETERS["track_reset"][0]
    exit_track_gate: float = PARAMETERS["exit_track_gate_rad"][0]
    exit_track_gain: float = PARAMETERS["exit_track_gain"][0]
    exit_track_reacquire: int = PARAMETERS["exit_track_reacquire"][0]
    angle_tube_radius: float = math.nan   # r_I [m] (robot.yaml); NaN: no exit-angle track

    def __post_init__(self):
        if not (math.isfinite(self.EI) and self.EI > 0):
            raise ValueError(f"EI must be finite and > 0 [N m^2], got {self.EI!r}")
        self.noise = NoiseStd.coerce(self.noise)
        for name, value, allowed in (("prior", self.prior, PRIORS), ("free_clamp", self.free_clamp, FREE_CLAMP),
                                     ("through_hole", self.through_hole, THROUGH_HOLE),
                                     ("prior_in_vessel", self.prior_in_vessel, ("", "hole"))):
            if value not in allowed:
                raise ValueError(f"parameter {name} must be one of {allowed}, got {value!r}")
        if int(self.prior_nodes) < 3:
            raise ValueError(f"parameter prior_nodes must be >= 3, got {self.prior_nodes!r}")
        if self.prior == "n_interval" and not (math.isfinite(self.n_min) and math.isfinite(self.n_max)
                                               and self.n_min < self.n_max):
            raise ValueError(f"parameters n_min < n_max must be finite, got {self.n_min!r}, {self.n_max!r}")
        nrm = np.asarray(self.surface_normal, float)
        if self.prior == "contact" and not (nrm.shape == (2,) and np.all(np.isfinite(nrm))
                                            and np.linalg.norm(nrm) > 0):
            raise ValueError("parameters surface_normal_x/y must be a finite non-zero vector")
        for name, value in (("friction_coefficient", self.friction_coefficient),
                            ("hole_friction", self.hole_friction)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"parameter {name} must be >= 0, got {value!r}")
        if not (math.isfinite(self.exit_angle_std) and self.exit_angle_std > 0):
            raise ValueError(f"parameter exit_angle_std_rad must be > 0 [rad], got {self.exit_angle_std!r}")
        if not (math.isfinite(self.vessel_exit_angle_std) and self.vessel_exit_angle_std >= 0):
            raise ValueError("parameter vessel_exit_angle_std_rad must be >= 0 [rad], got "
                             f"{self.vessel_exit_angle_std!r}")
        for name, value in (("inserted_length_std_m", self.inserted_length_std),
                            ("unseen_inserted_std_m", self.unseen_inserted_std), ("track_floor_m", self.track_floor)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"parameter {name} must be > 0 [m], got {value!r}")
        if not (math.isfinite(self.track_growth) and self.track_growth >= 0):
            raise ValueError(f"parameter track_growth must be >= 0, got {self.track_growth!r}")
        if int(self.track_reset) < 1:
            raise ValueError(f"parameter track_reset must be >= 1, got {self.track_reset!r}")
        if not (math.isfinite(self.contact_sigma) and self.contact_sigma > 0):
            raise ValueError(f"parameter contact_sigma must be > 0, got {self.contact_sigma!r}")
        if not (math.isfinite(self.exit_track_gate) and self.exit_track_gate >= 0):
            raise ValueError(f"parameter exit_track_gate_rad must be >= 0 [rad], got {self.exit_track_gate!r}")
        if not (math.isfinite(self.exit_track_gain) and 0 <= self.exit_track_gain <= 1):
            raise ValueError(f"parameter exit_track_gain must be in [0, 1], got {self.exit_track_gain!r}")
        if int(self.exit_track_reacquire) < 1:
            raise ValueError(f"parameter exit_track_reacquire must be >= 1, got {self.exit_track_reacquire!r}")
        if not (math.isnan(self.angle_tube_radius) or (math.isfinite(self.angle_tube_radius)
                                                       and self.angle_tube_radius > 0)):
            raise ValueError(f"angle_tube_radius must be > 0 [m] or NaN, got {self.angle_tube_radius!r}")

    @classmethod
    def from_parameters(cls, params: Mapping, EI: float, angle_tube_radius: float = math.nan) -> "ForceConfig":
        """From PARAMETERS' names (missing ones take their defaults; unknown names are refused, ValueError); EI
        [N m^2] and the angle tube's radius r_I [m] from robot.yaml (NaN: no exit-angle track)."""
        unknown = set(params) - set(PARAMETERS)
        if unknown:
            raise ValueError(f"unknown force parameter(s) {sorted(unknown)}")
        v = {k: params.get(k, d) for k, (d, _) in PARAMETERS.items()}
        return cls(EI=float(EI), noise=NoiseStd(centerline=float(v["noise_centerline_m"]),
                                                tip_angle=float(v["noise_tip_angle_rad"]), tip=float(v["noise_tip_m"])),
                   prior=str(v["prior"]), n_min=float(v["n_min"]), n_max=float(v["n_max"]),
                   surface_normal=(float(v["surface_normal_x"]), float(v["surface_normal_y"])),
                   friction_coefficient=float(v["friction_coefficient"]), prior_nodes=int(v["prior_nodes"]),
                   contact_sigma=float(v["contact_sigma"]), prior_in_vessel=str(v["prior_in_vessel"]),
                   hole_friction=float(v["hole_friction"]), free_clamp=str(v["free_clamp"]),
                   through_hole=str(v["through_hole"]), exit_angle_std=float(v["exit_angle_std_rad"]),
                   vessel_exit_angle_std=float(v["vessel_exit_angle_std_rad"]),
                   warm_start=bool(v["warm_start"]), inserted_length_std=float(v["inserted_length_std_m"]),
                   unseen_inserted_std=float(v["unseen_inserted_std_m"]), track_growth=float(v["track_growth"]),
                   track_floor=float(v["track_floor_m"]), track_reset=int(v["track_reset"]),
                   exit_track_gate=float(v["exit_track_gate_rad"]), exit_track_gain=float(v["exit_track_gain"]),
                   exit_track_reacquire=int(v["exit_track_reacquire"]),
                   angle_tube_radius=float(angle_tube_radius))


@dataclass
class ForceOutput:
    """One estimate as the node publishes it (TipForce, measured_cf), frame O, SI units.

    valid: the estimate holds; reason: why not, or the model that produced it ("whole wire", "through hole",
    "free clamp"); free: "no contact" with the shape explained, a known zero force (measured_cf = 0 is published);
    force [N] (2,), covariance [N^2] (2, 2) of (F_x, F_y); magnitude |F| [N], vertical P [N] (seed 000 eq. A9) and
    direction n_F (F = P (-n_F, 1) in the clamp frame at A, Howell's sign); residual [m], the RMS shape misfit;
    inserted_length [m], l_in of the through-hole fit (NaN for the other models)."""

    valid: bool
    reason: str
    free: bool = False
    force: np.ndarray = field(default_factory=lambda: np.zeros(2))
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))
    magnitude: float = 0.0
    vertical: float = 0.0
    direction: float = 0.0
    residual: float = 0.0
    inserted_length: float = math.nan


def published(est, model: str, clamp_angle: float, extra_var: float = 0.0,
              inserted_length: float = math.nan, extra_covariance=None) -> ForceOutput:
    """A valid estimate ``est`` (a ctr_force.sensing.ForceEstimate in the clamp frame at A) as the force node
    publishes it, a ForceOutput in frame O (reason ``model``, inserted_length [m] l_in of a through-hole fit, NaN
    otherwise): under a prior the posterior's |F| +- std along the force and its direction spread across it
    (phi = atan2(1, -n), d phi / d n = 1 / (1 + n^2); the supervisor's force bound uses it, with the shape-only
    covariance it would hold every poke at a few mN), plus ``extra_var``
    [N^2] along the wire's normal at its (fitted) end and ``extra_covariance`` (2x2 [N^2], clamp frame, or None);
    rotated by ``clamp_angle`` [rad] into frame O."""
    n, P, magnitude = est.n, est.P, est.magnitude
    cov_a = est.covariance  # the shape alone: huge along the wire, whose axial load it barely shows
    if est.prior_magnitude is not None:
        pm = est.prior_magnitude
        n, magnitude = pm.n_mean, pm.mean
        P = math.copysign(magnitude / math.hypot(1.0, n), est.P)
        u = np.array([-n, 1.0]) / math.hypot(1.0, n) * math.copysign(1.0, P)
        v = np.array([-u[1], u[0]])
        s_dir = magnitude * pm.n_std / (1.0 + n * n)
        cov_a = pm.std ** 2 * np.outer(u, u) + s_dir ** 2 * np.outer(v, v)
    if extra_var > 0.0:
        nu = np.array([-math.sin(est.tip_angle), math.cos(est.tip_angle)])
        cov_a = cov_a + extra_var * np.outer(nu, nu)
    if extra_covariance is not None:
        cov_a = cov_a + np.asarray(extra_covariance, float)
    r = _rot(clamp_angle)
    return ForceOutput(True, model, force=r @ (P * np.array([-n, 1.0])), covariance=r @ cov_a @ r.T,
                       magnitude=float(magnitude), vertical=float(P), direction=float(n),
                       residual=float(est.residual), inserted_length=float(inserted_length))


class ExitAngleTrack:
    """The wire's exit angle theta_L1 at A [rad, frame O] through the vessel: vision's, checked against the angle
    tube's encoder (not in the seeds).

    The angle tube is a precurved tube of radius r_I (robot.yaml): extended by dl_I its tangent turns by
    dl_I / r_I.  The wire leaves its bore short of that tangent by the bore deficit (seed 000 Sec. 6.1), which grows
    with the turn from zero to a limit and changes little after it, so between two frames the wire's exit angle
    normally turns by between 0 and dl_I / r_I; with the tube still (mode II) it stays put.  ``update(measured,
    l_I)``: the prediction is that interval from the track's last value.  A measured angle within ``gate`` of it is
    taken, as the interval's nearest point plus ``gain`` of the rest (the frame-to-frame noise averaged where the
    tube does not turn): "taken".  One further off is not used ("off"), the track going on by the interval's
    middle, unless it is the ``reacquire``-th in a row off the track by departures within ``gate`` of each other:
    then the wire really moved in its bore (on the rod world the inner pair can snap across the bore's clearance
    by tens of mrad while the tube barely turns) and the measured angle is the track's again ("reacquired").  Why:
    vision's exit angle is the force estimate's largest error (about 0.25 mN per mrad through the hole on the
    demo's wire), and on rendered frames it jumps by 20-50 mrad now and then; in one recorded demo four such
    frames read 14-27 mN for a 0.7 mN load, the contact relief moved the stage on them and left 8.7 mN on the
    tissue.  Out of the vessel the track is empty (``reset``): vision fits another model there (a load along the
    wire allowed, ctr_vision.pipeline's load_in_vessel), whose exit angle under the poke's load lay 17-20 mrad from
    the in-vessel fit's in a Monte Carlo scene; carried over, it took an outlier that agreed with it and rejected
    the good frames after it.  The first frame in the vessel starts the track."""

    def __init__(self, radius: float, gate: float, gain: float, reacquire: int = 5):
        self.radius, self.gate, self.gain, self.reacquire = float(radius), float(gate), float(gain), int(reacquire)
        self.angle = math.nan      # [rad] the track's last value
        self.l_I = math.nan        # [m] the angle tube's joint at it
        self._off: list[float] = []   # departures [rad] of the frames in a row off the track

    def follow(self, measured: float, l_I: float) -> None:
        """The track is the measured angle [rad] at joint l_I [m] (a new start, or vision's taken again)."""
        self.angle, self.l_I, self._off = float(measured), float(l_I), []

    def reset(self) -> None:
        """Out of the vessel: no track (the next update starts it)."""
        self.angle, self.l_I, self._off = math.nan, math.nan, []

    def update(self, measured: float, l_I: float) -> tuple[float, str]:
        """(the exit angle [rad], "taken" | "off" | "reacquired") for a frame with vision's exit angle ``measured``
        [rad] and the angle tube's joint ``l_I`` [m] at its stamp; "off": the angle is the track's and the frame's
        own is not to be used.  A track without a value (or a non-finite input) takes the measured angle."""
        if not (math.isfinite(self.angle) and math.isfinite(measured) and math.isfinite(l_I)):
            self.follow(measured, l_I)
            return float(measured), "taken"
        turn = (l_I - self.l_I) / self.radius
        lo, hi = self.angle + min(turn, 0.0), self.angle + max(turn, 0.0)
        nearest = min(max(measured, lo), hi)
        self.l_I = float(l_I)
        departure = measured - nearest
        if abs(departure) <= self.gate:
            self.angle, self._off = nearest + self.gain * departure, []
            return self.angle, "taken"
        self._off.append(departure)
        if len(self._off) >= self.reacquire and max(self._off) - min(self._off) <= self.gate:
            self.follow(measured, l_I)
            return float(measured), "reacquired"
        if len(self._off) >= self.reacquire:
            self._off = self._off[1:]
        self.angle = 0.5 * (lo + hi)
        return self.angle, "off"


class ForcePipeline:
    """``estimate(obs, length, mode)`` for each observation in turn (it keeps the previous estimate as the next
    fit's start and the tracked inserted length); ``counts`` the models used, for diagnostics."""

    def __init__(self, config: ForceConfig):
        self.cfg = config
        self._normal = np.asarray(config.surface_normal, float) / max(np.linalg.norm(config.surface_normal), 1e-300)
        self.previous = None     # the last valid whole-wire estimate (warm start)
        self._hole = None        # (free length [m], the last valid through-hole fit): warm start and l_in's track
        self._off: list[float] = []   # loaded lengths L - l_in [m] vision implied on the frames in a row off the track
        self.counts = {"estimates": 0, "estimates_valid": 0, "whole_wire": 0, "free_clamp": 0, "through_hole": 0,
                       "exit_angle_off_track": 0, "exit_angle_reacquired": 0}
        self.exit_track = None if not (config.exit_track_gate > 0 and math.isfinite(config.angle_tube_radius)) \
            else ExitAngleTrack(config.angle_tube_radius, config.exit_track_gate, config.exit_track_gain,
                                config.exit_track_reacquire)
        self.failures: dict[str, int] = {}   # re-estimates that raised, by "<model>: <error type>"

    # ------------------------------------------------------------------ the prior
    def prior(self, exit_angle: float, relative_tip_angle: float, in_vessel: bool):
        """The direction prior in the clamp frame at A (sensing's prior forms).  n_min/n_max are the seed's
        interval for a wire bent towards +y of the clamp frame; bent the other way the same situation is the
        mirrored interval [-n_max, -n_min] (beam.py's mirror symmetry).  In the vessel with ``prior_in_vessel``
        "hole": the cone about the normal (-sin theta_L, cos theta_L) on the side the wire is bent to, i.e.
        about n_F = tan theta_L."""
        cfg = self.cfg
        if cfg.prior_in_vessel == "hole" and in_vessel:
            th = relative_tip_angle
            return ("contact", math.copysign(1.0, th) * np.array([-math.sin(th), math.cos(th)]), cfg.hole_friction)
        if cfg.prior == "n_interval":
            lo, hi = cfg.n_min, cfg.n_max
            return ("n_interval", lo, hi) if relative_tip_angle >= 0.0 else ("n_interval", -hi, -lo)
        if cfg.prior == "contact":
            return ("contact", _rot(-exit_angle) @ self._normal, cfg.friction_coefficient)
        return None

    # ------------------------------------------------------------------ one observation
    def estimate(self, obs: Observation, length: float, mode=None, angle_tube: float | None = None) -> ForceOutput:
        """The estimate for a validated observation (ctr_common.inputs.Observation, frame O) of a wire of free
        length ``length`` [m] (joint guide_wire, > 0), the controller's mode ``mode`` (int, None without one) and the
        angle tube's joint ``angle_tube`` [m] at the image's stamp (the encoders; None: vision's exit angle as it
        is).  In the vessel the clamp's angle is the exit-angle track's (ExitAngleTrack), and a frame whose exit
        angle is off the track gives no estimate (``counts`` "exit_angle_off_track"; "exit_angle_reacquired" the
        times the track took vision's again)."""
        self.counts["estimates"] += 1
        if not obs.valid:
            return ForceOutput(False, "observation invalid")
        if not (math.isfinite(length) and length > 0):
            return ForceOutput(False, f"wire length {length!r} m must be > 0")
        th1, off = self._exit_angle(obs.exit_angle, angle_tube, wire_through_hole(mode))
        if off:
            return ForceOutput(False, f"exit angle {1e3 * (obs.exit_angle - th1):+.1f} mrad off the angle tube's "
                                      "track (vision's jumped, or the wire moved in the bore): not used")
        try:
            th_rel, tip_a, cl_a = observation_to_clamp_frame(obs.exit, th1, obs.tip_angle, tip=obs.tip,
                                                             centerline=obs.centerline)
        except ValueError as err:
            return ForceOutput(False, f"estimate_force: {err}")
        in_vessel = wire_through_hole(mode)
        if not in_vessel:
            self._hole = None
        model, delta, extra_var, extra_cov = "whole wire", 0.0, 0.0, None
        est = None
        if self.cfg.through_hole == "every_frame" and in_vessel and cl_a is not None:
            hr, clamp_cov = self._in_vessel(obs, length, th1, th_rel, tip_a, cl_a)
            if hr is not None and (hr.estimate.valid or hr.estimate.free):
                est, model, extra_cov = hr.estimate, "through hole", clamp_cov
                extra_var = hr.normal_force_var_length if hr.estimate.valid else 0.0
        if est is None:
            est = self._whole_wire(length, th1, th_rel, tip_a, cl_a, in_vessel)
            if isinstance(est, ForceOutput):
                return est
            est, model, delta, extra_var, extra_cov = self._fallbacks(est, obs, length, th1, th_rel, tip_a, cl_a,
                                                                      mode)
        if not est.valid:
            return self._invalid(est, est.reason, th1 + delta)
        if model == "whole wire":
            self.previous = est
        self.counts["estimates_valid"] += 1
        self.counts[model.replace(" ", "_")] += 1
        hole = self._hole[1].inserted_length if model == "through hole" and self._hole is not None else math.nan
        return published(est, model, th1 + delta, extra_var, hole, extra_cov)

    def _exit_angle(self, measured: float, angle_tube, in_vessel: bool) -> tuple[float, bool]:
        """(the clamp's angle [rad] for this frame, whether the frame is off the exit-angle track): vision's
        ``measured``, or in the vessel the track's."""
        track = self.exit_track
        if track is None or angle_tube is None or not math.isfinite(angle_tube):
            return measured, False
        if not in_vessel:
            track.reset()
            return measured, False
        angle, status = track.update(measured, angle_tube)
        if status != "taken":
            self.counts["exit_angle_off_track" if status == "off" else "exit_angle_reacquired"] += 1
        return angle, status == "off"

    def _whole_wire(self, length, th1, th_rel, tip_a, cl_a, in_vessel):
        """Seed 000's tip-loaded wire A..B under the prior: the ForceEstimate, or a ForceOutput (invalid) when the
        prior holds no load that bends the wire this way."""
        cfg = self.cfg
        prior = self.prior(th1, th_rel, in_vessel)
        try:
            return estimate_force(length, cfg.EI, th_rel, tip=tip_a, centerline=cl_a, noise_std=cfg.noise,
                                  prior=prior, contact_sigma=cfg.contact_sigma, prior_nodes=cfg.prior_nodes,
                                  initial=self.previous if cfg.warm_start else None)
        except ValueError as err:
            # "no contact" is the shape's verdict alone (normal force within contact_sigma std of zero), so a nearly
            # straight wire that noise bends to the cone's far side is still known to be free (measured_cf = 0,
            # which the controller's force-sensing rule relies on); a load outside the cone is not known
            reason, free = f"estimate_force: {err}", False
            if prior is not None:
                try:
                    shape = estimate_force(length, cfg.EI, th_rel, tip=tip_a, centerline=cl_a, noise_std=cfg.noise,
                                           contact_sigma=cfg.contact_sigma)
                except ValueError:
                    shape = None
                if shape is not None and not shape.valid and shape.no_contact:
                    reason, free = f"{shape.reason}; {reason}", shape.free
                    if free:
                        return self._invalid(shape, reason, th1)
            return ForceOutput(False, reason, free=free)

    def _in_vessel(self, obs, length, th1, th_rel, tip_a, cl_a):
        """The through-hole fit (estimate_force_in_vessel) with a measurement of l_in as one more residual
        (inserted_prior, _inserted_prior), started from the last fit's l_in plus the feed since, and the
        covariance vision's exit angle adds to it (_clamp_covariance): (HoleFit, 2x2 [N^2] clamp frame);
        (None, None) when the fit raised (counted in failures), the covariance None for an invalid fit.  Why a
        measurement of l_in: on a short wire just seated (1.6 mm free, 0.08 mm through) the shape alone hardly
        tells where H is, and the fit put it 0.6 mm too far back with twice the load (the harness's rendered
        procedure)."""
        cfg = self.cfg
        prev = self._hole
        inserted_prior = self._inserted_prior(obs, length)
        hint = inserted_prior[0]
        initial = prev[1] if prev is not None and cfg.warm_start else None
        hr = self._attempt("through hole", lambda: estimate_force_in_vessel(
            length, cfg.EI, th_rel, tip_a, cl_a, noise_std=cfg.noise, initial=initial,
            prior=lambda th_h: self.prior(th1, th_h, True), inserted_hint=hint, contact_sigma=cfg.contact_sigma,
            inserted_prior=inserted_prior))
        if hr is not None and hr.estimate.valid and not math.isfinite(hr.normal_force_var_length):
            self._count("through hole: the loaded length's uncertainty not finite")
            hr = None
        if hr is not None and hr.estimate.valid:
            self._hole = (length, hr)
        elif hr is None or not hr.estimate.free:
            self._hole = None
        # else no load within contact_sigma (a wire the contact relief has straightened through the hole): its
        # shape does not show where H is, so the track goes on from the last loaded fit plus the feed
        clamp_cov = self._clamp_covariance(obs, length, th1, hr, inserted_prior) if hr is not None and \
            hr.estimate.valid else None
        return hr, clamp_cov

    def _clamp_covariance(self, obs, length, th1, hr, inserted_prior):
        """The covariance [N^2] (2x2, clamp frame at A) that vision's exit angle (the clamp's tangent, which the
        through-hole fit takes as exact) adds to the fit's load: g g^T std^2, g = dF/d theta_L1 by one more fit with
        the observation turned by CLAMP_STEP about A (warm-started from ``hr``: 2-4 model evaluations, about
        0.6 ms), std = vessel_exit_angle_std (None when it is 0: nothing added).  Why: a turn of the clamp by delta
        moves the load at H by about 1.2 x 3 EI delta / s_H^2 (2 mN per degree at s_H = 1.5 mm), and vision's exit
        angle is off by 0.26 deg RMS on rendered through-hole frames where it hands over its hole, by 0.2-0.3 deg
        in the harness's rendered procedure: the largest error of the in-vessel estimate, which the fit's own
        covariance left out (bench/bench_force_rendered.py: with the true exit angle the normal-component error's
        p95 falls to a quarter; the 95 % band held the truth on 55-60 % of the frames without this term).  Not
        covered: a wire turned at the hole whose kink vision does not see, or a hole it reports where there is
        none, where its exit angle is 1-3 deg off.  When the turned fit raises or does not converge, the linear
        cantilever's 3 EI / s_H^2 along the normal at H stands for g (counted in failures)."""
        cfg = self.cfg
        std = cfg.vessel_exit_angle_std
        if std == 0.0:
            return None
        est = hr.estimate
        th_t = th1 + CLAMP_STEP
        turned = None
        try:
            th_rel, tip_a, cl_a = observation_to_clamp_frame(obs.exit, th_t, obs.tip_angle, tip=obs.tip,
                                                             centerline=obs.centerline)
        except ValueError:
            cl_a = None
        if cl_a is not None:
            turned = self._attempt("through hole, clamp turned", lambda: estimate_force_in_vessel(
                length, cfg.EI, th_rel, tip_a, cl_a, noise_std=cfg.noise, initial=hr,
                prior=lambda th_h: self.prior(th_t, th_h, True), inserted_hint=hr.inserted_length,
                contact_sigma=cfg.contact_sigma, inserted_prior=inserted_prior))
        if turned is not None and turned.converged and np.all(np.isfinite(turned.estimate.force)):
            g = (_rot(CLAMP_STEP) @ turned.estimate.force - est.force) / CLAMP_STEP
        else:
            self._count("through hole: clamp sensitivity from the linear cantilever")
            nu = np.array([-math.sin(est.tip_angle), math.cos(est.tip_angle)])
            g = 3.0 * cfg.EI / hr.loaded_length ** 2 * nu
        return std * std * np.outer(g, g)

    def _inserted_prior(self, obs, length) -> tuple:
        """(mean, std) [m] of l_in for this frame.  The track: the last valid fit's l_in plus the wire fed since
        (the cantilever A..H keeps its length while the wire slides through the hole), its std the fit's own
        grown by track_growth of the feed.  Vision's inserted length (its kinked fit, inserted_length_std) when
        it agrees with the track within 3 std, or when there is no track.  A kink vision saw where the track
        says otherwise is taken as its error (counted: 'vision's inserted length off the track') unless it
        persists for track_reset frames in a row AS A HOLE WOULD: a hole is fixed in the tissue, so the loaded
        length L - l_in it implies stays put while the wire slides; off-track kinks whose loaded lengths spread
        more than 3 sqrt(2) inserted_length_std start the count again (the stent's end pushed along the wire
        looks like a kink that moves with the stent; taken after 0.9 s of it, it put H 1.5 mm too far from A
        and read a third of the load with a third of its std, in the demo).  Without either: N(0,
        unseen_inserted_std^2), a tip just through."""
        cfg = self.cfg
        seen = obs.inserted_length
        track = None
        if self._hole is not None:
            prev_len, fit = self._hole
            feed = length - prev_len
            std = math.hypot(fit.inserted_length_std if math.isfinite(fit.inserted_length_std) else 0.0,
                             cfg.track_growth * abs(feed), cfg.track_floor)
            track = (max(fit.inserted_length + feed, 0.0), std)
        if seen is None:
            self._off = []
            return track if track is not None else (0.0, cfg.unseen_inserted_std)
        vision = (seen, cfg.inserted_length_std)
        if track is None or abs(seen - track[0]) <= 3.0 * math.hypot(track[1], vision[1]):
            self._off = []
            return vision
        self._count("vision's inserted length off the track")
        loaded = length - seen
        if self._off and max(abs(loaded - x) for x in self._off) > 3.0 * math.sqrt(2.0) * cfg.inserted_length_std:
            self._off = []          # not one fixed hole: the count starts again at this kink
        self._off.append(loaded)
        if len(self._off) >= cfg.track_reset:
            self._off = []
            return vision
        return track

    def _fallbacks(self, est, obs, length, th1, th_rel, tip_a, cl_a, mode):
        """The re-estimates for a fit that leaves the shape unexplained or runs n to its bound: the free clamp
        (``free_clamp``; with ``always`` for every observation), then, in the vessel, the through-hole fit
        (``through_hole`` fallback).  Returns (estimate, model, the clamp's turn delta [rad], the normal-force
        variance the clamp's or the loaded length's uncertainty adds [N^2], the through-hole fit's clamp covariance
        (_clamp_covariance) or None)."""
        cfg = self.cfg
        # a shape the whole-wire fit explains with no normal load (free; at n's bound because a zero load leaves
        # its direction free) leaves neither re-estimate anything to explain
        explained_free = est.free and not est.residual_too_large

        def failed(e):
            return not e.valid and (e.residual_too_large or e.at_bound) and not explained_free

        model, delta, extra_var = "whole wire", 0.0, 0.0
        if cfg.free_clamp == "always" or (cfg.free_clamp == "fallback" and failed(est)):
            fc = self._attempt("free clamp", lambda: estimate_force_free_clamp(
                length, cfg.EI, th_rel, tip=tip_a, centerline=cl_a, noise_std=cfg.noise,
                exit_angle_std=cfg.exit_angle_std, prior=lambda d: self.prior(th1 + d, th_rel - d, wire_through_hole(
                    mode)), contact_sigma=cfg.contact_sigma, prior_nodes=cfg.prior_nodes))
            if fc is not None and not math.isfinite(fc.normal_force_var_delta):
                fc = None                  # delta's effect on the force unknown: its covariance would be infinite
                self._count("free clamp: delta's uncertainty not finite")
            if fc is not None and (fc.estimate.valid or cfg.free_clamp == "always"):
                est, model, delta, extra_var = fc.estimate, "free clamp", fc.delta, fc.normal_force_var_delta
            elif fc is not None and fc.estimate.free:
                est = fc.estimate          # explained with the clamp turned, and "no contact": a known zero
        extra_cov = None
        if cfg.through_hole == "fallback" and failed(est) and wire_through_hole(mode) and cl_a is not None:
            hr, clamp_cov = self._in_vessel(obs, length, th1, th_rel, tip_a, cl_a)
            if hr is not None and (hr.estimate.valid or hr.estimate.free):
                est, model, delta, extra_cov = hr.estimate, "through hole", 0.0, clamp_cov
                extra_var = hr.normal_force_var_length if hr.estimate.valid else 0.0
        return est, model, delta, extra_var, extra_cov

    def _invalid(self, est, reason: str, clamp_angle: float) -> ForceOutput:
        """An invalid estimate as published.  A "no contact" verdict (est.free: the normal load within
        contact_sigma std of zero and the shape explained) is a known zero force, and carries the band it was
        judged in, along the wire's normal at its fitted end (clamp frame), nothing across, rotated by
        ``clamp_angle`` [rad] into frame O; any other invalid estimate carries zeros.  The zero's std is the normal
        load's std s widened to s (1 + contact_sigma / BAND_Z): its 95 % band (+-BAND_Z std) then holds every load
        the verdict admits, an estimate up to contact_sigma s from zero and that estimate's own 95 % band (with
        the estimate's s alone, a true load between BAND_Z s and contact_sigma s was outside the band of a
        verdict that had admitted it)."""
        if not est.free:
            return ForceOutput(False, reason)
        widen = 1.0 + self.cfg.contact_sigma / BAND_Z
        var = (widen * float(est.normal_force_std)) ** 2 if math.isfinite(est.normal_force_std) else 0.0
        nu = np.array([-math.sin(est.tip_angle), math.cos(est.tip_angle)])
        r = _rot(clamp_angle)
        return ForceOutput(False, reason, free=True, covariance=r @ (var * np.outer(nu, nu)) @ r.T,
                           residual=float(est.residual))

    def _attempt(self, name: str, call):
        """One re-estimate, call(); a ValueError it raises is counted as '<name>: <error type>' and gives None."""
        try:
            return call()
        except ValueError as err:
            self._count(f"{name}: {type(err).__name__}")
            return None

    def _count(self, cause: str) -> None:
        self.failures[cause] = self.failures.get(cause, 0) + 1

