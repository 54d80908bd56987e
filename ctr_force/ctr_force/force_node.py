"""Force node (issue 6): the guide wire's tip force from each observation, by ctr_force.sensing.estimate_force.

A thin adapter (no mechanics here): frame changes, the noise model and the direction prior as parameters.

Subscribes guidewire/observation (ctr_msgs/GuideWireObservation, frame O) and measured_js (a deep polled queue,
ctr_common.node_util.JointFeed; joint guide_wire = l_II, the wire's free length, which is the observed arc
length from A to B).
Each observation is validated in its callback and estimated on a thread of the node's own
(ctr_common.worker.LatestWorker): an observation that arrives while the one before still waits replaces it (counted
in diagnostics as observations_skipped), so an estimate is never more than one fit older than its observation.
Per valid observation:
  1. clamp frame at A: points p_A = R(-theta_L1) (p_O - A) for the tip B and the centreline; relative tip angle
     theta_L = theta_L2 - theta_L1 (docs/architecture.md "Robot model"; estimate_force's input convention);
  2. estimate_force(l_II, EI, theta_L, tip, centerline, noise_std, prior, initial = the previous estimate) with EI of
     robot.yaml (StentRobot.from_yaml: E pi d^4 / 64);
  3. back to frame O: F_O = R(theta_L1) F_A, Cov_O = R Cov_A R^T.
Publishes (stamp = the observation's, frame_id "ctr_O")
  force/estimate (ctr_msgs/TipForce): valid, force (frame O), magnitude |F|, vertical P, direction n_F, covariance,
    residual.  valid = false with zero force / magnitude / P / n (and NaN-free zeros elsewhere) when the
    observation is invalid or the estimate is not valid (no contact, bad fit, outside the model); then its reason is
    logged (throttled) and counted in diagnostics.
  measured_cf (geometry_msgs/WrenchStamped, force only): the same force, published when the estimate is valid, and
    as zero when the estimate is invalid for "no contact" (no normal force above contact_sigma std: a straight
    wire) unless the shape is also unexplained ("residual too large").  For any other failure nothing is
    published, so a consumer's staleness watchdog notices.

The direction prior (parameter ``prior``): the load component along the wire barely shows in the shape, so |F| is
only meaningful under a prior on the load direction (ctr_force.sensing, docs/seeds.md).  With a prior the published
force is the posterior under it: direction n_F = the posterior mean of n, magnitude = the posterior mean of |F|,
P = sign(P_fit) magnitude / sqrt(1 + n_F^2), force = R(theta_L1) P (-n_F, 1); the covariance is the posterior's
Gaussian approximation (std of |F| along the force, the direction's spread across it).  Without a prior ("none")
the maximum-likelihood fit and its shape-only covariance are published as they are.
  "none"        no prior;
  "n_interval"  n_F uniform in the load-angle between n_min and n_max;
  "contact"     the friction cone (friction_coefficient) about the tissue surface normal (surface_normal_x/y, frame
                O, pointing from the surface towards the wire), rotated into the clamp frame per observation.
DEFAULT: "n_interval" with n_min = tan 30 deg, n_max = tan 60 deg, the interval seed 000 Sec. 5 itself assumes for
the vessel-wall contact it senses.  It needs no scene knowledge (unlike "contact", whose surface normal the node
cannot know), and it keeps |F| bounded where the shape alone leaves the axial load unobservable.

The prior in the vessel (parameter ``prior_in_vessel``, subscribes controller/state, LATCHED_QOS): in ORIENT and
ADVANCE the wire's tip is in the hole it punctured (seed 000 Sec. 6.2: mode I and II follow the puncture), and a
hole carries a load transverse to the wire plus friction (ctr_sim.world, "Inside the vessel").  "hole" then uses
the friction cone (hole_friction) about the wire's own normal at its tip, on the side it is bent to, in place of
``prior``; "" keeps ``prior`` in every mode.  A controller/state older than 1 s counts as none (``prior``).
Measured on a demo run's 240 ORIENT/ADVANCE observations replayed offline: the contact prior about the agar
surface's normal read the load +8.3 % (p50, p95 |error| 11.6 %), the hole prior +2.1 % (p95 5.6 %).

The wire through the hole (parameter ``through_hole``): once the tip is through the hole H (ORIENT and ADVANCE),
the wire is loaded at H, not at its end: the cantilever is A..H and the inserted part lies straight beyond H,
with a kink there (ctr_sim.world, "Inside the vessel"), which the tip-loaded model of the whole wire cannot
explain ("residual too large"; in a demo run's mode II every estimate failed so, and the supervisor held the
feed for lost force sensing).  ``fallback`` then re-estimates with
ctr_force.sensing.estimate_force_through_hole, which searches the inserted length (in ADVANCE from the last one
plus the feed); the hole prior is taken about the wire's normal at H, and the loaded length's uncertainty is added
to the covariance along that normal.  ``prefer`` also does so on every ADVANCE frame that the whole-wire fit does
not explain as free: once the wire is fed on, the whole-wire fit explains it too, with a load along the straight
part, and passes while it reads the hole's load 50-80 % low.  Off by default; suite.yaml takes ``fallback`` (the
procedure seats the tip before mode I), not ``prefer``, whose ~20-35 ms a frame the 2-core machine cannot spare
(README "Known gaps").  History: with the wire barely inserted and vision's exit angle 4 deg off, the search once
found spurious inserted lengths of 0.1-0.65 mm (|F| +121 % p50, the whole-wire fit +97 %).

The clamp (parameter ``free_clamp``): step 1's frame comes from vision's exit angle, itself an observation (a
demo run: -0.7 to +1.9 deg against the truth, largest with the wire nearly straight); taken as exact, a wrong one
makes the shape look kinked at A ("residual too large") or, worse, fit another load.  ``fallback`` re-estimates
with the clamp turned by the delta that best explains the shape under a N(0, exit_angle_std^2) prior
(ctr_force.sensing.estimate_force_free_clamp) when the fit with the clamp fixed leaves the shape unexplained or
runs n to its bound; ``always`` does so for every observation; ``off`` (default here; suite.yaml sets
``fallback``) never.  The output is then rotated
by theta_L1 + delta, and delta's uncertainty is added to the covariance along the wire's normal at its tip.  Cost:
~15 warm-started shape fits, 30-50 ms per such frame on the demo's wire (a first version, ~25 cold fits, slowed
the force node to ~2 estimates per second after the mode I turn).  Demo runs: force unknown for 31.6 s of the
turn without it; with it 4.1 s in one run (391 estimates in 64 s), 33.3 s in another, where the fit runs n to
its bound with the clamp free too.  A three-parameter fit (the clamp angle inside the
Gauss-Newton) would cost about one fit.
"""
from __future__ import annotations

import math
import re

import numpy as np
from ctr_msgs.msg import ControllerState, GuideWireObservation, TipForce
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node

from ctr_common.inputs import FRAME_O, JointHistory, parse_observation, wire_through_hole
from ctr_common.node_util import (DEFAULT_QOS, ControllerModeWatch, Diagnostics, JointFeed, declare, now_seconds,
                                  run)
from ctr_common.validate import DropCounter, InputError
from ctr_common.worker import LatestWorker
from ctr_force.sensing import (NoiseStd, estimate_force, estimate_force_free_clamp, estimate_force_through_hole,
                               observation_to_clamp_frame)
from ctr_kinematics.stent_robot import StentRobot

# the counter of estimations that raised (an observation already counted accepted on its topic)
ESTIMATION = "force_estimation"

PRIORS = ("none", "n_interval", "contact")


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


class ForceNode(Node):
    """force/estimate and measured_cf from guidewire/observation + measured_js (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("force_node", **kwargs)
        p = lambda *a: declare(self, *a)  # noqa: E731
        robot_yaml = p("robot_yaml", "", "path of robot.yaml ('' = ctr_kinematics' own config/robot.yaml)")
        noise = dict(
            centerline=p("noise_centerline_m", 5e-6,
                         "std of each observed centreline point [m] (1/4 px of a 20 um/px microscope)"),
            tip_angle=p("noise_tip_angle_rad", math.radians(0.5), "std of the observed tip angle [rad]"),
            tip=p("noise_tip_m", 10e-6, "std of the observed tip point [m] (1/2 px at 20 um/px)"))
        self.prior_kind = p("prior", "n_interval", "direction prior: none | n_interval | contact")
        n_min = p("n_min", math.tan(math.radians(30)), "n_interval prior: lower bound of n_F [1]")
        n_max = p("n_max", math.tan(math.radians(60)), "n_interval prior: upper bound of n_F [1]")
        normal = np.array([p("surface_normal_x", 0.0, "contact prior: tissue surface normal x, frame O [1]"),
                           p("surface_normal_y", -1.0, "contact prior: tissue surface normal y, frame O [1]")])
        mu = p("friction_coefficient", 0.3, "contact prior: friction coefficient of the tissue [1]")
        self.prior_nodes = p("prior_nodes", 17, "quadrature nodes of the prior's posterior [count]; CPU ~ "
                             "1.5 ms per node per observation")
        self.contact_sigma = p("contact_sigma", 3.0, "no contact when |F_normal| < this many std [1]")
        self.prior_in_vessel = p("prior_in_vessel", "", "prior in ORIENT/ADVANCE (controller/state): '' = prior, "
                                 "or hole (friction cone about the wire's normal at its tip)")
        self.hole_friction = p("hole_friction", 0.1, "hole prior: friction coefficient of the hole's load [1]")
        self.free_clamp = p("free_clamp", "off", "vision's exit angle (the clamp) as uncertain "
                            "(ctr_force.sensing.estimate_force_free_clamp): off | fallback (when the fit with it "
                            "fixed leaves the shape unexplained or runs to n's bound; 30-50 ms per such frame) | "
                            "always")
        self.through_hole = p("through_hole", "off", "in ORIENT/ADVANCE, a fit that leaves the shape unexplained "
                              "or runs to n's bound is redone for a wire loaded at the hole with its inserted part "
                              "straight beyond it (ctr_force.sensing.estimate_force_through_hole; 25-35 ms): "
                              "off | fallback | prefer (also every ADVANCE frame the whole-wire fit does not "
                              "explain as free is redone so, and the through-hole estimate replaces it when valid)")
        self.exit_angle_std = p("exit_angle_std_rad", math.radians(1.0),
                                "free clamp: std of vision's exit angle [rad] (measured -0.7..+1.9 deg in a demo)")
        self.warm_start = p("warm_start", True, "start each fit from the previous valid estimate [bool]")
        self.max_obs_age = p("max_observation_age_s", 0.5, "observations older than this are dropped [s]")
        self.max_js_age = p("max_joint_age_s", 0.5, "measured_js messages older than this are dropped [s]")
        self.max_js_gap = p("joint_max_gap_s", 0.5, "largest gap between an observation and the l_II used [s]")
        if self.prior_nodes < 3:
            raise ValueError("parameter prior_nodes must be >= 3")
        if self.prior_kind not in PRIORS:
            raise ValueError(f"parameter prior must be one of {PRIORS}, got {self.prior_kind!r}")
        if self.free_clamp not in ("off", "fallback", "always"):
            raise ValueError(f"parameter free_clamp must be off, fallback or always, got {self.free_clamp!r}")
        if self.through_hole not in ("off", "fallback", "prefer"):
            raise ValueError(f"parameter through_hole must be off, fallback or prefer, got {self.through_hole!r}")
        if not (math.isfinite(self.exit_angle_std) and self.exit_angle_std > 0):
            raise ValueError(f"parameter exit_angle_std_rad must be > 0 [rad], got {self.exit_angle_std!r}")
        if self.prior_in_vessel not in ("", "hole"):
            raise ValueError(f"parameter prior_in_vessel must be '' or 'hole', got {self.prior_in_vessel!r}")
        if not (math.isfinite(self.hole_friction) and self.hole_friction >= 0):
            raise ValueError(f"parameter hole_friction must be >= 0, got {self.hole_friction!r}")
        self.noise = NoiseStd.coerce(noise)  # ValueError names a bad field
        self._n_interval = (float(n_min), float(n_max))
        self._normal, self._mu = normal, float(mu)
        for name in ("max_observation_age_s", "max_joint_age_s", "joint_max_gap_s"):
            if not self.get_parameter(name).value > 0:
                raise ValueError(f"parameter {name} must be > 0 [s]")
        self.EI = StentRobot.from_yaml(robot_yaml or None).wire_EI
        self._check_prior()
        self.joints = JointHistory(("guide_wire",))
        self.previous = None
        self.invalid = DropCounter()
        self._counts = {"estimates": 0, "estimates_valid": 0, "free_clamp": 0, "through_hole": 0}
        self._hole_track = None   # (guide_wire [m], inserted length [m]) of the last valid through-hole estimate
        self.diag = Diagnostics(self, status_fn=self._status)
        self.pub_est = self.create_publisher(TipForce, "force/estimate", DEFAULT_QOS)
        self.pub_cf = self.create_publisher(WrenchStamped, "measured_cf", DEFAULT_QOS)
        self.joint_feed = JointFeed(self, self.joints, self.max_js_age)
        # the fit (5-50 ms, more on a loaded machine) runs on a thread of its own, for the newest observation
        self.worker = LatestWorker(lambda job: self._estimate(*job), "force-worker",
                                   on_error=lambda exc: self.diag.drop(
                                       ESTIMATION, InputError("processing_error", repr(exc))))
        self.create_subscription(GuideWireObservation, "guidewire/observation", self._on_observation, DEFAULT_QOS)
        self.mode_watch = (ControllerModeWatch(self, self.diag)
                           if self.prior_in_vessel or self.through_hole != "off" else None)

    def close(self):
        """Before destroy_node: the estimation thread, then the joint feed's polled subscription."""
        self.worker.close()
        self.joint_feed.close()

    def _check_prior(self):
        """Refuse malformed prior parameters at start-up (ValueError naming the parameter)."""
        lo, hi = self._n_interval
        if self.prior_kind == "n_interval" and not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"parameters n_min < n_max must be finite, got {lo!r}, {hi!r}")
        if self.prior_kind == "contact":
            if not (np.all(np.isfinite(self._normal)) and np.linalg.norm(self._normal) > 0):
                raise ValueError("parameters surface_normal_x/y must be a finite non-zero vector")
            if not (math.isfinite(self._mu) and self._mu >= 0):
                raise ValueError(f"parameter friction_coefficient must be >= 0, got {self._mu!r}")
            self._normal = self._normal / np.linalg.norm(self._normal)

    def _prior(self, exit_angle: float, relative_tip_angle: float):
        """The direction prior in the clamp frame at A. n_min/n_max are the seed's interval for a wire bent
        towards +y of the clamp frame (load pushing back towards the clamp); for a wire bent the other way the
        same physical situation is the mirrored interval [-n_max, -n_min] (beam.py's mirror symmetry).  In the
        vessel (module docstring) the hole prior: the cone about the tip's normal (-sin theta_L, cos theta_L)
        on the side the wire is bent to (the load bends it there), i.e. about n_F = tan theta_L."""
        if self.prior_in_vessel == "hole" and self._in_vessel():
            th = relative_tip_angle
            side = math.copysign(1.0, th)
            return ("contact", side * np.array([-math.sin(th), math.cos(th)]), self.hole_friction)
        if self.prior_kind == "n_interval":
            lo, hi = self._n_interval
            return ("n_interval", lo, hi) if relative_tip_angle >= 0.0 else ("n_interval", -hi, -lo)
        if self.prior_kind == "contact":
            return ("contact", _rot(-exit_angle) @ self._normal, self._mu)
        return None

    def _status(self):
        extra = dict(self._counts, prior=self.prior_kind, estimates_invalid=self.invalid.dropped,
                     observations_skipped=self.worker.skipped)
        extra.update({f"estimates_invalid.{k}": v for k, v in sorted(self.invalid.counts.items())})
        return 0, "ok", extra

    # --- inputs -------------------------------------------------------------------------------------------------
    def _mode(self):
        """The controller's mode (ControllerState.MODE_*), None without a recent controller/state or a watch."""
        return None if self.mode_watch is None else self.mode_watch.mode()

    def _in_vessel(self) -> bool:
        return wire_through_hole(self._mode())

    def _on_observation(self, msg: GuideWireObservation):
        try:
            obs = parse_observation(msg, now_seconds(self), self.max_obs_age)
            if obs.valid:
                self.joint_feed.update()
            length = self.joints.at(obs.stamp, self.max_js_gap)["guide_wire"] if obs.valid else None
            if length is not None and not length > 0:
                raise InputError("bad_wire_length", f"guide_wire = {length!r} m must be > 0")
        except InputError as err:
            self.diag.drop("guidewire/observation", err)
            return
        self.diag.counter("guidewire/observation").ok()
        self.worker.submit((msg, obs, length))

    def _estimate(self, msg: GuideWireObservation, obs, length):
        """The estimate for one validated observation (worker thread; the newest one waiting)."""
        self._counts["estimates"] += 1
        if not obs.valid:
            self._publish_invalid(msg.header, "observation invalid", free=False)
            return
        th1 = obs.exit_angle
        try:
            th_rel, tip_a, cl_a = observation_to_clamp_frame(obs.exit, th1, obs.tip_angle, tip=obs.tip,
                                                             centerline=obs.centerline)
        except ValueError as err:
            self._publish_invalid(msg.header, f"estimate_force: {err}", free=False)
            return
        prior = self._prior(th1, th_rel)
        try:
            est = estimate_force(length, self.EI, th_rel, tip=tip_a, centerline=cl_a, noise_std=self.noise,
                                 prior=prior, contact_sigma=self.contact_sigma, prior_nodes=self.prior_nodes,
                                 initial=self.previous if self.warm_start else None)
        except ValueError as err:  # e.g. the prior's friction cone holds no load that bends the wire this way
            # "no contact" is the shape's verdict alone (normal force within contact_sigma std of zero), so a
            # nearly straight wire that noise bends to the cone's far side is still known to be free (published
            # as measured_cf = 0, which the controller's force-sensing rule relies on); a load outside the cone
            # is not known (measured: 36 of 73 free-wire frames of a demo run failed here before this fallback)
            reason, free = f"estimate_force: {err}", False
            if prior is not None:
                try:
                    shape = estimate_force(length, self.EI, th_rel, tip=tip_a, centerline=cl_a,
                                           noise_std=self.noise, contact_sigma=self.contact_sigma)
                except ValueError:
                    shape = None
                if shape is not None and not shape.valid and shape.no_contact:
                    reason, free = f"{shape.reason}; {reason}", shape.free
            self._publish_invalid(msg.header, reason, free)
            return
        est, delta, extra_var = self._fallbacks(est, length, th1, th_rel, tip_a, cl_a)
        if not est.valid:
            self._publish_invalid(msg.header, est.reason, est.free)
            return
        self.previous = est
        n, P, magnitude = est.n, est.P, est.magnitude
        cov_a = est.covariance  # the shape alone: huge along the wire, whose axial load it barely shows
        if est.prior_magnitude is not None:
            pm = est.prior_magnitude
            n, magnitude = pm.n_mean, pm.mean
            P = math.copysign(magnitude / math.hypot(1.0, n), est.P)
            # Under the stated prior the honest uncertainty is the posterior's: |F| +- std along the force and
            # its direction spread (phi = atan2(1, -n), d phi / d n = 1 / (1 + n^2)) across it. The supervisor's
            # force bound uses this; with the shape-only covariance it would hold every poke at a few mN.
            u = np.array([-n, 1.0]) / math.hypot(1.0, n) * math.copysign(1.0, P)
            v = np.array([-u[1], u[0]])
            s_dir = magnitude * pm.n_std / (1.0 + n * n)
            cov_a = pm.std ** 2 * np.outer(u, u) + s_dir ** 2 * np.outer(v, v)
        if extra_var > 0.0:   # the clamp's own uncertainty, along the wire's normal at its tip (delta method)
            nu = np.array([-math.sin(est.tip_angle), math.cos(est.tip_angle)])
            cov_a = cov_a + extra_var * np.outer(nu, nu)
        r = _rot(th1 + delta)   # the fitted clamp: the observed exit angle turned by delta
        force = r @ (P * np.array([-n, 1.0]))
        cov = r @ cov_a @ r.T
        out = TipForce()
        out.header = msg.header
        out.valid = True
        out.force.x, out.force.y = float(force[0]), float(force[1])
        out.magnitude, out.vertical, out.direction = float(magnitude), float(P), float(n)
        out.covariance = [float(v) for v in cov.ravel()]
        out.residual = float(est.residual)
        self.pub_est.publish(out)
        self._publish_wrench(msg.header, force)
        self._counts["estimates_valid"] += 1

    def _fallbacks(self, est, length, th1, th_rel, tip_a, cl_a):
        """The re-estimates for a fit that leaves the shape unexplained or runs n to its bound: the free clamp
        (``free_clamp``; with ``always`` for every observation), then, in the vessel, the wire loaded at the hole
        with a straight part beyond it (``through_hole``).  Returns (estimate, the clamp's turn delta [rad], the
        normal-force variance its uncertainty or the loaded length's adds [N^2])."""
        # A shape the whole-wire fit explains with no normal load (free: a known zero; at n's bound because a zero
        # load leaves its direction free) leaves neither re-estimate anything to explain: a turned clamp cannot
        # straighten a straight wire further, nor the hole's load bend it.  They cost 54 and 35 ms on such a wire
        # (more under load) and only delayed the stream: in a recording of the free-space mode I session (ORIENT
        # counts as in the vessel) both ran on most frames, 16 estimates came in 3.9 s, and the gaps latched
        # "force sensing lost" holds (the wire turned 1.4 deg where the session needs 3).
        explained_free = est.free and not est.residual_too_large

        def failed(e):
            return not e.valid and (e.residual_too_large or e.at_bound) and not explained_free

        delta = extra_var = 0.0
        if self.free_clamp == "always" or (self.free_clamp == "fallback" and failed(est)):
            fc = self._attempt("free clamp", lambda: estimate_force_free_clamp(
                length, self.EI, th_rel, tip=tip_a, centerline=cl_a, noise_std=self.noise,
                exit_angle_std=self.exit_angle_std, prior=lambda d: self._prior(th1 + d, th_rel - d),
                contact_sigma=self.contact_sigma, prior_nodes=self.prior_nodes))
            if fc is not None and not math.isfinite(fc.normal_force_var_delta):
                fc = None                  # delta's effect on the force unknown: its covariance would be infinite
                self.invalid.drop("free clamp: delta's uncertainty not finite")
            if fc is not None and (fc.estimate.valid or self.free_clamp == "always"):
                est, delta, extra_var = fc.estimate, fc.delta, fc.normal_force_var_delta
                self._counts["free_clamp"] += 1
            elif fc is not None and fc.estimate.free:
                est = fc.estimate          # explained with the clamp turned, and "no contact": a known zero
        # "prefer", in ADVANCE: a wire fed on through the hole is explained by the tip-loaded whole wire too, with a
        # load along its straight part, and that fit passes as valid while it reads the hole's load 50-80 % low
        # (ctr_force/test/test_force_node.py: 2 mm fed on, -71 %; a demo run's mode II: -71 % p50).  Not in
        # ORIENT, where the tip is only seated (~0.07 mm in) and the whole-wire fit reads the load to +1 % (p50):
        # the search's added uncertainty in the inserted length there lifted the 95 % bound over the limit and
        # held the turn for 84 s of a demo run
        mode = self._mode()
        advance = mode == ControllerState.MODE_ADVANCE
        wanted = failed(est) or (self.through_hole == "prefer" and not explained_free and advance)
        if self.through_hole != "off" and wanted and wire_through_hole(mode) and cl_a is not None:
            # in ADVANCE the inserted length is tracked: the last one plus the feed since (a narrower search)
            prev = self._hole_track if advance else None
            hint = None if prev is None else prev[1] + (length - prev[0])
            hr = self._attempt("through hole", lambda: estimate_force_through_hole(
                length, self.EI, th_rel, tip_a, cl_a, noise_std=self.noise,
                prior=lambda th_h: self._prior(th1, th_h), contact_sigma=self.contact_sigma,
                prior_nodes=self.prior_nodes, inserted_hint=hint))
            self._hole_track = (length, hr.inserted_length) if hr is not None and hr.estimate.valid else None
            if hr is not None and hr.estimate.valid and not math.isfinite(hr.normal_force_var_length):
                hr = None                  # the loaded length's effect on the force unknown (infinite covariance)
                self.invalid.drop("through hole: the loaded length's uncertainty not finite")
            if hr is not None and (hr.estimate.valid or hr.estimate.free):
                est, delta, extra_var = hr.estimate, 0.0, (hr.normal_force_var_length if hr.estimate.valid else 0.0)
                self._counts["through_hole"] += 1
        return est, delta, extra_var

    def _attempt(self, name: str, call):
        """One re-estimate, call(); a ValueError it raises is counted as invalid cause '<name>: <error type>' and
        gives None."""
        try:
            return call()
        except ValueError as err:
            self.invalid.drop(f"{name}: {type(err).__name__}")
            return None

    # --- outputs ------------------------------------------------------------------------------------------------
    def _publish_invalid(self, header, reason: str, free: bool):
        """force/estimate with valid = false; free (ForceEstimate.free: "no contact" with an explained shape) also
        publishes measured_cf = 0, the known zero force."""
        # one count per stated reason, keyed by its words (numbers removed)
        causes = [" ".join(w for w in part.split(":")[0].split(" (")[0].split() if not re.search(r"\d", w))
                  for part in reason.split("; ")]
        log = [self.invalid.drop(c) for c in causes]
        if any(log):
            self.get_logger().warning(f"force estimate invalid: {reason} (published with valid=false; counted in "
                                      "diagnostics; logged at most every 5 s per reason)")
        out = TipForce()
        out.header = header
        out.valid = False
        self.pub_est.publish(out)
        if free:
            self._publish_wrench(header, np.zeros(2))

    def _publish_wrench(self, header, force):
        w = WrenchStamped()
        w.header.stamp = header.stamp
        w.header.frame_id = FRAME_O
        w.wrench.force.x, w.wrench.force.y = float(force[0]), float(force[1])
        self.pub_cf.publish(w)


def main(args=None):
    return run(ForceNode, args=args)


if __name__ == "__main__":
    main()
