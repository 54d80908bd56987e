"""Simulated stage and tube-actuator driver (seed 000 Sec. 6), a pure module (no rclpy, no clocks, no threads).

The bench of Wei & Simaan 2012 (seed 000 Sec. 6.1): a Cartesian XYZ stage of Velmex Unislide slides under PID
position control at 1 kHz, "backlash of up to 0.2 mm", and three coaxial linear actuators (angle tube, stent
pusher, guide wire) driven the same way.  The operator (through the controller) sends joint VELOCITIES
(``servo_jv``); the driver turns them into a position setpoint and closes a position loop on the motor encoder.

Model, per axis i (all six joints of docs/architecture.md, SI units: m, m/s, m/s^2, N, kg, s):

1. Setpoint generator.  The last accepted velocity command v_cmd (clamped to +-max_velocity) is approached by the
   setpoint velocity v_sp with |dv_sp/dt| <= max_acceleration; the setpoint x_sp integrates v_sp and is kept in
   [min, max] of ``robot.yaml`` section ``joints``: near a limit v_sp is bounded by sqrt(2 a_max d) (d the
   distance left), so the setpoint brakes at a_max into the limit instead of hitting it.  A joint whose last
   command is older than ``command_timeout`` (default 50 ms), and every joint while the estop is set, gets
   v_cmd = 0: it decelerates at max_acceleration to rest and then holds its position.
2. Position loop (1 kHz, zero-order hold): u = Kp e + Ki int(e) dt + Kd (v_sp - v_m), e = x_sp - x_m, with the
   motor-side (encoder) position x_m and velocity v_m; u is saturated at +-force_limit and the integrator is frozen
   while saturated in the direction of e (conditional anti-windup).  Gains in N/m, N/(m s), N s/m.
3. Plant: the motor, screw and carriage lumped into one translating mass with viscous friction,
       m dv_m/dt = u + f - b v_m,      dx_m/dt = v_m,
   integrated EXACTLY over each control period for the held u (mass m [kg], damping b [N s/m]).  f [N] is the
   world's load on the carriage along the axis (``set_loads``; the guide wire's axial load, ctr_sim.world
   WorldState.feed_load, 0 on the other axes); it reaches the motor only while the backlash play is closed on
   the side it pushes the carriage to, so the drive force u (measured_js effort) carries it as a real actuator's
   current does (what the controller's feed-force observer reads, ctr_control.supervisor.FeedForceModel).  Continuous
   closed loop (unsaturated): m s^3 + (b + Kd) s^2 + Kp s + Ki = Kp s + Ki + Kd s (times x_sp), a type-2 loop:
   zero steady-state error to a ramp with Ki > 0, and e_ss = b v / Kp with Ki = 0.
4. Backlash between the motor/encoder and the carriage: a dead band of width h (default 0.2 mm on the stage axes,
   0 on the tube actuators).  The carriage x_c stays put while |x_m - x_c| < h/2 and is dragged along at the band
   edge otherwise (massless play, so the plant mass is not decoupled inside the band).  Initially x_c = x_m.

``measured()`` reports what the slides' encoders report: the MOTOR-side position x_m and velocity v_m.  The world
must use ``true_positions()``, the CARRIAGE positions x_c.  After a reversal they differ by up to h; this
unobservable error is why the seed (Sec. 6.1) needs vision feedback.

A ROS node is a thin adapter: call ``command(names, velocities, arrival_time)`` on each servo_jv message with the
node's clock, ``set_estop`` on the estop topic, ``step(dt)`` from a timer, and publish ``measured()`` and
``health()``.  The driver keeps its own simulated time ``time`` [s], advanced only by ``step``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np
import yaml

from ctr_common.contract import JOINT_NAMES

from . import _driver_core

STAGE_JOINTS = JOINT_NAMES[:3]
CONTROL_PERIOD = _driver_core.CONTROL_PERIOD  # [s] the seed's 1 kHz position loop (seed 000 Sec. 6.1)
LIMIT_TOLERANCE = _driver_core.LIMIT_TOLERANCE  # [m] a setpoint this close to a joint limit is "at the limit"


def pole_placement_gains(mass: float, damping: float, omega: float) -> tuple[float, float, float]:
    """PID gains that put the three closed-loop poles of the lumped plant at s = -omega (a triple pole).

    Plant m x'' + b x' = u with u = Kp e + Ki int(e) + Kd e'; the characteristic polynomial
    m s^3 + (b + Kd) s^2 + Kp s + Ki equals m (s + omega)^3 for
    Kp = 3 m omega^2 [N/m], Ki = m omega^3 [N/(m s)], Kd = 3 m omega - b [N s/m].
    mass [kg] > 0, damping [N s/m] >= 0, omega [rad/s] > 0; raises ValueError if Kd would be negative.
    Not from the seed (which gives no gains); a standard design choice.
    """
    for name, value, low in (("mass", mass, 0.0), ("omega", omega, 0.0)):
        if not math.isfinite(value) or value <= low:
            raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    if not math.isfinite(damping) or damping < 0.0:
        raise ValueError(f"damping must be finite and >= 0, got {damping!r}")
    kd = 3.0 * mass * omega - damping
    if kd < 0.0:
        raise ValueError(f"omega too small for damping: Kd = 3 m omega - b = {kd} < 0")
    return 3.0 * mass * omega**2, mass * omega**3, kd


@dataclass(frozen=True)
class AxisParams:
    """One axis: limits (robot.yaml `joints`) and drive model (driver.yaml). SI units, see the module docstring."""

    name: str
    min: float  # [m]
    max: float  # [m]
    max_velocity: float  # [m/s]
    max_acceleration: float  # [m/s^2]
    mass: float = 0.5  # [kg] lumped motor + screw + carriage
    damping: float = 20.0  # [N s/m] viscous friction b
    force_limit: float = 50.0  # [N] drive saturation
    kp: float | None = None  # [N/m]; None: pole placement at bandwidth
    ki: float | None = None  # [N/(m s)]
    kd: float | None = None  # [N s/m]
    bandwidth: float = 100.0  # [rad/s] triple closed-loop pole used when a gain is None
    backlash: float = 0.0  # [m] dead-band width h

    def __post_init__(self) -> None:
        for key in ("min", "max", "max_velocity", "max_acceleration", "mass", "damping", "force_limit",
                    "bandwidth", "backlash"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"axis {self.name}: {key} must be a finite number, got {value!r}")
        if not self.max > self.min:
            raise ValueError(f"axis {self.name}: max ({self.max}) must exceed min ({self.min})")
        for key in ("max_velocity", "max_acceleration", "mass", "force_limit", "bandwidth"):
            if getattr(self, key) <= 0.0:
                raise ValueError(f"axis {self.name}: {key} must be > 0, got {getattr(self, key)}")
        for key in ("damping", "backlash"):
            if getattr(self, key) < 0.0:
                raise ValueError(f"axis {self.name}: {key} must be >= 0, got {getattr(self, key)}")
        defaults = pole_placement_gains(self.mass, self.damping, self.bandwidth)
        for key, default in zip(("kp", "ki", "kd"), defaults):
            value = getattr(self, key)
            if value is None:
                object.__setattr__(self, key, default)
            elif not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0.0:
                raise ValueError(f"axis {self.name}: {key} must be finite and >= 0, got {value!r}")


@dataclass
class Health:
    """Diagnostics summary of the driver (plain data for a diagnostic_msgs adapter)."""

    rejected_nonfinite: int
    rejected_unknown_joint: int
    rejected_malformed: int
    ignored_during_estop: int
    velocity_clamped: int
    limit_hits: dict[str, int]
    time_since_last_command: float  # [s]; inf before the first command
    estop: bool
    timed_out: list[str] = field(default_factory=list)  # joints stopped by the command timeout
    saturated: list[str] = field(default_factory=list)  # joints whose drive force is at its limit


def load_axes(robot_yaml: str, driver_yaml: str | None = None) -> list[AxisParams]:
    """Axis parameters: limits from robot.yaml `joints`, drive model from driver.yaml `axes` (per joint, optional,
    with a `default` entry and a `stage_default` entry for the three stage axes).  Returns them in JOINT_NAMES order."""
    with open(robot_yaml, "r", encoding="utf-8") as fh:
        robot = yaml.safe_load(fh)
    if not isinstance(robot, dict) or not isinstance(robot.get("joints"), dict):
        raise ValueError(f"{robot_yaml}: missing mapping 'joints'")
    drive: dict = {}
    if driver_yaml is not None:
        with open(driver_yaml, "r", encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
        if not isinstance(doc, dict):
            raise ValueError(f"{driver_yaml}: top level must be a mapping")
        drive = doc.get("axes", {}) or {}
        if not isinstance(drive, dict):
            raise ValueError(f"{driver_yaml}: 'axes' must be a mapping")
        unknown = set(drive) - set(JOINT_NAMES) - {"default", "stage_default"}
        if unknown:
            raise ValueError(f"{driver_yaml}: unknown axes {sorted(unknown)}")
    axes = []
    for name in JOINT_NAMES:
        limits = robot["joints"].get(name)
        if not isinstance(limits, dict):
            raise ValueError(f"{robot_yaml}: joints.{name} missing")
        params: dict = {}
        params.update(drive.get("default", {}) or {})
        if name in STAGE_JOINTS:
            params.update(drive.get("stage_default", {}) or {})
        params.update(drive.get(name, {}) or {})
        for key in ("min", "max", "max_velocity", "max_acceleration"):
            if key not in limits:
                raise ValueError(f"{robot_yaml}: joints.{name}.{key} missing")
            params[key] = float(limits[key])
        try:
            axes.append(AxisParams(name=name, **params))
        except TypeError as exc:
            raise ValueError(f"axis {name}: bad driver parameter ({exc})") from None
    return axes


class StageDriverModel:
    """Six-axis driver: velocity commands in, encoder (measured) and carriage (true) positions out.

    axes: sequence of AxisParams for exactly JOINT_NAMES (in any order); command_timeout [s] (seed-independent
    safety default 50 ms); initial_positions: mapping joint -> position [m] (default: the lower joint limit
    clamped up to 0, e.g. stage at 0, guide_wire at its min unless given).

    The model's arithmetic (items 1-4 of the module docstring) is compiled (src/driver_core.cpp,
    ``ctr_sim._driver_core.DriverModel``): the same code runs in the driver node's 1 kHz thread, in the
    closed-loop harness and in the tests.  This class checks and converts the Python side's arguments.
    """

    def __init__(self, axes: Sequence[AxisParams], command_timeout: float = 0.05,
                 initial_positions: Mapping[str, float] | None = None) -> None:
        by_name = {a.name: a for a in axes}
        if sorted(by_name) != sorted(JOINT_NAMES) or len(axes) != len(JOINT_NAMES):
            raise ValueError(f"axes must be exactly {JOINT_NAMES}, got {[a.name for a in axes]}")
        if not math.isfinite(command_timeout) or command_timeout <= 0.0:
            raise ValueError(f"command_timeout must be finite and > 0, got {command_timeout!r}")
        self.axes = [by_name[n] for n in JOINT_NAMES]
        self.command_timeout = float(command_timeout)
        lo = np.array([a.min for a in self.axes])
        hi = np.array([a.max for a in self.axes])
        x0 = np.clip(np.zeros(6), lo, hi)
        if initial_positions is not None:
            for name, value in initial_positions.items():
                if name not in JOINT_NAMES:
                    raise ValueError(f"initial_positions: unknown joint {name!r}")
                i = JOINT_NAMES.index(name)
                if not math.isfinite(value) or not lo[i] <= value <= hi[i]:
                    raise ValueError(f"initial_positions[{name}] = {value!r} outside the joint limits")
                x0[i] = float(value)
        self._fmax = np.array([a.force_limit for a in self.axes])
        self.core = _driver_core.DriverModel(list(JOINT_NAMES), [compiled_axis(a) for a in self.axes],
                                             self.command_timeout, x0.tolist())

    @classmethod
    def from_yaml(cls, robot_yaml: str, driver_yaml: str | None = None, **kwargs) -> "StageDriverModel":
        """Build from robot.yaml (`joints` limits) and driver.yaml (`axes`, optional `command_timeout` [s])."""
        if driver_yaml is not None and "command_timeout" not in kwargs:
            with open(driver_yaml, "r", encoding="utf-8") as fh:
                doc = yaml.safe_load(fh) or {}
            if "command_timeout" in doc:
                kwargs["command_timeout"] = float(doc["command_timeout"])
        return cls(load_axes(robot_yaml, driver_yaml), **kwargs)

    @property
    def time(self) -> float:
        """The model's simulated time [s], advanced only by ``step``."""
        return self.core.time

    # ---------------------------------------------------------------- inputs
    def command(self, names: Sequence[str], velocities: Iterable[float], arrival_time: float | None = None) -> bool:
        """Accept one servo_jv message: joint names and velocities [m/s]; arrival_time [s] on the driver's clock
        (default: now).  A message with an unknown or repeated joint name, mismatched lengths or any non-finite
        value is refused as a whole (counted in health, returns False).  Joints not named keep their previous
        command and its own timeout clock.  Velocities above max_velocity are clamped (counted).  During estop
        every command is ignored (counted) and after the estop is released a fresh command is needed."""
        try:
            vel = [float(v) for v in velocities]
            names = [str(n) for n in names]
        except (TypeError, ValueError):
            vel, names = [0.0], []  # refused as malformed by the core (lengths differ)
        return self.core.command(names, vel, None if arrival_time is None else float(arrival_time))

    def set_estop(self, engaged: bool) -> None:
        """Engage (True) or release (False) the emergency stop: all axes decelerate at max_acceleration to rest
        and hold; commands are ignored while engaged and forgotten on release."""
        self.core.set_estop(bool(engaged))

    # ---------------------------------------------------------------- simulation
    def set_loads(self, loads: Mapping[str, float]) -> None:
        """The world's load [N] on the named axes' carriages along each axis's positive direction (module docstring,
        item 3), held until set again.  ValueError for an unknown joint, a non-finite value or one beyond the
        axis's force_limit (the axis keeps its previous load)."""
        for name, f in loads.items():
            if name not in JOINT_NAMES:
                raise ValueError(f"set_loads: unknown joint {name!r} (joints: {', '.join(JOINT_NAMES)})")
            if not self.core.set_load(JOINT_NAMES.index(name), float(f)):
                raise ValueError(f"set_loads: load on {name} must be finite and within its force_limit, got {f!r} N")

    def step(self, dt: float = CONTROL_PERIOD) -> None:
        """Advance the simulation by dt [s], a positive whole multiple of the 1 kHz control period."""
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        n = round(dt / CONTROL_PERIOD)
        if n < 1 or abs(n * CONTROL_PERIOD - dt) > 1e-9:
            raise ValueError(f"dt must be a whole multiple of the control period {CONTROL_PERIOD} s, got {dt!r}")
        self.core.step(int(n))

    # ---------------------------------------------------------------- outputs
    def measured(self) -> dict:
        """measured_js content: {'name': JOINT_NAMES, 'position': encoder x_m [m], 'velocity': encoder v_m [m/s],
        'effort': drive force u [N]} (numpy arrays, copies).  Motor side: backlash is NOT in these numbers."""
        c = self.core
        return {"name": list(JOINT_NAMES), "position": np.array(c.position), "velocity": np.array(c.velocity),
                "effort": np.array(c.force)}

    def true_positions(self) -> dict[str, float]:
        """The carriage (load-side) positions [m] that move the robot in the world: encoder minus backlash."""
        return dict(zip(JOINT_NAMES, self.core.carriage))

    def setpoint(self) -> tuple[np.ndarray, np.ndarray]:
        """The internal position setpoint [m] and setpoint velocity [m/s] (JOINT_NAMES order), for logs and tests."""
        return np.array(self.core.setpoint), np.array(self.core.setpoint_velocity)

    def health(self) -> Health:
        """Counts of refused commands, time since the newest command [s], limit hits per joint, estop state."""
        c = self.core
        return health_of(c.time, c.command_times, c.force, self._fmax, c.limit_hits, c.estop, c.counts,
                         self.command_timeout)


def compiled_axis(a: AxisParams):
    """The compiled model's parameters of one axis (``ctr_sim._driver_core.AxisParams``)."""
    p = _driver_core.AxisParams()
    for key in ("min", "max", "max_velocity", "max_acceleration", "mass", "damping", "force_limit", "kp", "ki",
                "kd", "backlash"):
        setattr(p, key, float(getattr(a, key)))
    return p


def health_of(time_s, command_times, force, force_limit, limit_hits, estop, counts, command_timeout) -> Health:
    """Health from the model's state: time [s], per-joint command times [s], drive forces [N] and their limits,
    limit hits, estop, refusal counts (a dict of Health's counters) and the command timeout [s]."""
    t_cmd = np.asarray(command_times, dtype=float)
    newest = float(np.max(t_cmd))
    timed_out = (time_s - t_cmd) > command_timeout
    return Health(limit_hits={n: int(c) for n, c in zip(JOINT_NAMES, limit_hits)},
                  time_since_last_command=time_s - newest if math.isfinite(newest) else math.inf,
                  estop=bool(estop),
                  timed_out=[n for n, t in zip(JOINT_NAMES, timed_out) if t],
                  saturated=[n for n, f, fm in zip(JOINT_NAMES, force, force_limit) if abs(f) >= fm],
                  **{k: int(v) for k, v in counts.items()})
