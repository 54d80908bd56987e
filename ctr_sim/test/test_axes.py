"""Tests of ctr_sim.axes against independent references: the continuous closed-loop ODE (solve_ivp), the
analytic trapezoidal setpoint, the steady-state ramp error of the PD loop (b v / Kp) and the dead-band geometry."""

import math
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ctr_common.contract import JOINT_NAMES
from ctr_sim.axes import (CONTROL_PERIOD, AxisParams, StageDriverModel, load_axes,
                          pole_placement_gains)

HERE = os.path.dirname(os.path.abspath(__file__))
ROBOT_YAML = os.path.join(HERE, "..", "..", "ctr_kinematics", "config", "robot.yaml")
DRIVER_YAML = os.path.join(HERE, "..", "config", "driver.yaml")
IX = JOINT_NAMES.index("stage_x")


def make_driver(**overrides):
    axes = load_axes(ROBOT_YAML, DRIVER_YAML)
    if overrides:
        axes = [AxisParams(**{**a.__dict__, **overrides}) if a.name == "stage_x" else a for a in axes]
    return StageDriverModel(axes)


def run(driver, profile, duration):
    """Command profile(t) on stage_x every period (a 1 kHz controller); return times, encoder, setpoint, carriage."""
    n = round(duration / CONTROL_PERIOD)
    out = np.zeros((n + 1, 4))
    out[0] = [0.0, driver.measured()["position"][IX], driver.setpoint()[0][IX], driver.true_positions()["stage_x"]]
    for k in range(n):
        v = profile(driver.time)
        if v is not None:
            assert driver.command(["stage_x"], [v], driver.time)
        driver.step()
        out[k + 1] = [driver.time, driver.measured()["position"][IX], driver.setpoint()[0][IX],
                      driver.true_positions()["stage_x"]]
    return out


def trapezoid(t, v, a):
    """Setpoint of a constant velocity command v from rest with acceleration limit a (independent closed form)."""
    ta = abs(v) / a
    return np.where(t < ta, 0.5 * math.copysign(a, v) * t**2, 0.5 * v * ta + v * (t - ta))


def closed_loop_ode(ax, ref, ref_vel, t_end, delay=0.0):
    """Continuous PID + plant, m x'' = Kp e + Ki int e + Kd e' - b x' (the sampled 1 kHz loop differs from it
    by O(h omega) of the tracking error)."""
    def rhs(t, y):
        x, v, z = y
        e = ref(t - delay) - x
        u = ax.kp * e + ax.ki * z + ax.kd * (ref_vel(t - delay) - v)
        return [v, (u - ax.damping * v) / ax.mass, e]
    return solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0], dense_output=True, rtol=1e-10, atol=1e-14, max_step=1e-3)


def test_gains_place_triple_pole():
    m, b, w = 0.5, 20.0, 100.0
    kp, ki, kd = pole_placement_gains(m, b, w)
    roots = np.roots([m, b + kd, kp, ki])
    np.testing.assert_allclose(roots, [-w, -w, -w], rtol=1e-4)
    with pytest.raises(ValueError, match="Kd"):
        pole_placement_gains(1.0, 100.0, 1.0)


def test_tracks_velocity_profile_like_the_continuous_closed_loop():
    drv = make_driver()
    ax = drv.axes[IX]
    v, a = 1.0e-3, ax.max_acceleration
    data = run(drv, lambda t: v, 0.4)
    t = data[:, 0]
    # setpoint equals the analytic trapezoid
    np.testing.assert_allclose(data[:, 2], trapezoid(t, v, a), atol=1e-12)
    sol = closed_loop_ode(ax, lambda s: trapezoid(max(s, 0.0), v, a),
                          lambda s: min(a * max(s, 0.0), v), 0.4)
    x_ode = sol.sol(t)[0]
    err = data[:, 2] - data[:, 1]
    assert np.max(np.abs(err)) > 8e-7  # the transient tracking error (about 0.9 um) is visible ...
    np.testing.assert_allclose(data[:, 1], x_ode, atol=5e-8)  # ... and matches the ODE to ~5 % of it
    # type-2 loop (Ki > 0): the ramp error dies out
    assert abs(err[-1]) < 1e-9


def test_pd_ramp_error_is_b_v_over_kp():
    drv = make_driver(ki=0.0)
    ax = drv.axes[IX]
    v = 1.5e-3
    data = run(drv, lambda t: v, 0.5)
    e_ss = ax.damping * v / ax.kp
    assert e_ss > 1e-6
    np.testing.assert_allclose(data[-1, 2] - data[-1, 1], e_ss, rtol=1e-6)


def test_backlash_dead_band_on_reversal():
    drv = make_driver()
    h = drv.axes[IX].backlash
    assert h == pytest.approx(0.2e-3)
    data = run(drv, lambda t: 1e-3 if t < 0.5 else -1e-3, 1.2)
    i_rev = int(np.argmax(data[:, 2]))  # setpoint turning point
    # going forward the carriage trails the encoder by half the band, after the reversal it leads by half
    assert data[i_rev - 1, 1] - data[i_rev - 1, 3] == pytest.approx(h / 2, abs=1e-9)
    assert data[-1, 1] - data[-1, 3] == pytest.approx(-h / 2, abs=1e-9)
    # after the reversal the carriage stands still until the motor has crossed the whole band h
    top = np.max(data[:, 1])
    still = data[:, 1] > top - h + 1e-7
    after = np.arange(len(data)) > i_rev
    carriage_top = np.max(data[:, 3])
    assert np.all(data[still & after, 3] == pytest.approx(carriage_top, abs=1e-12))
    # the encoder (measured_js) does not show it: it moves back as commanded
    assert data[-1, 1] == pytest.approx(data[-1, 2], abs=1e-6)


def test_position_velocity_acceleration_limits():
    drv = make_driver()
    j = JOINT_NAMES.index("angle_tube")
    ax = drv.axes[j]
    vs, xs = [], []
    ticks = int(round((ax.max / ax.max_velocity + 1.5) / CONTROL_PERIOD))   # to the limit at speed, then 1.5 s
    for _ in range(ticks):
        drv.command(["angle_tube"], [5.0 * ax.max_velocity])  # above the limit: clamped
        drv.step()
        x, v = drv.setpoint()
        xs.append(x[j])
        vs.append(v[j])
    xs, vs = np.array(xs), np.array(vs)
    enc = drv.measured()["position"][j]
    assert xs.max() <= ax.max
    assert xs[-1] == ax.max and enc == pytest.approx(ax.max, abs=1e-8)
    assert ax.max - xs[-2500] > 1e-4  # it did travel into the limit at speed
    assert np.max(np.abs(vs)) <= ax.max_velocity + 1e-15
    dv = np.diff(np.concatenate([[0.0], vs]))
    # a_max h per step, braking into the limit included (the snap onto the limit removes < 1 nm/step worth)
    assert np.sum(np.abs(dv) > ax.max_acceleration * CONTROL_PERIOD * (1 + 1e-9)) <= 1
    assert np.max(np.abs(dv)) <= ax.max_acceleration * CONTROL_PERIOD * (1 + 1e-9) + 2e-6
    h = drv.health()
    assert h.limit_hits["angle_tube"] == 1 and h.velocity_clamped == ticks
    assert sum(h.limit_hits.values()) == 1


def test_stops_when_commands_go_silent():
    drv = make_driver()
    ax = drv.axes[IX]
    v = 2.0e-3
    data = run(drv, lambda t: v if t < 0.2 else None, 0.5)
    t = data[:, 0]
    # last command at t = 0.199, timeout 50 ms, then deceleration v/a_max = 0.1 s
    t_stop = 0.199 + drv.command_timeout + v / ax.max_acceleration + 2 * CONTROL_PERIOD
    sp = data[:, 2]
    held = t >= t_stop
    assert np.ptp(sp[held]) == 0.0
    moving = (t > 0.2) & (t < 0.199 + drv.command_timeout)
    assert np.all(np.diff(sp[moving]) > 0)  # still moving before the timeout
    # braking distance of the setpoint = v^2 / (2 a)
    x_at_timeout = np.interp(0.199 + drv.command_timeout + CONTROL_PERIOD, t, sp)
    assert sp[-1] - x_at_timeout == pytest.approx(v**2 / (2 * ax.max_acceleration), rel=0.03)
    assert abs(drv.measured()["velocity"][IX]) < 1e-6
    assert "stage_x" in drv.health().timed_out


def test_estop_stops_and_ignores_commands():
    drv = make_driver()
    ax = drv.axes[IX]
    run(drv, lambda t: 2e-3, 0.2)
    drv.set_estop(True)
    assert not drv.command(["stage_x"], [2e-3])
    n_stop = round(2e-3 / ax.max_acceleration / CONTROL_PERIOD) + 1
    for _ in range(n_stop):
        drv.command(["stage_x"], [2e-3])
        drv.step()
    assert drv.setpoint()[1][IX] == 0.0
    h = drv.health()
    assert h.estop and h.ignored_during_estop == n_stop + 1
    drv.set_estop(False)
    drv.step(0.05)
    assert drv.setpoint()[1][IX] == 0.0  # a fresh command is needed after release


def test_refuses_bad_commands():
    drv = make_driver()
    assert not drv.command(["stage_x"], [float("nan")])
    assert not drv.command(["stage_x", "elbow"], [1e-3, 0.0])
    assert not drv.command(["stage_x", "stage_y"], [1e-3])
    assert not drv.command(["stage_x", "stage_x"], [1e-3, 1e-3])
    assert not drv.command(["stage_x"], [1e-3], float("inf"))
    h = drv.health()
    assert (h.rejected_nonfinite, h.rejected_unknown_joint, h.rejected_malformed) == (2, 1, 2)
    assert h.time_since_last_command == math.inf
    drv.step(0.1)
    assert np.all(drv.measured()["position"] == drv.measured()["position"])
    assert drv.setpoint()[1][IX] == 0.0
    with pytest.raises(ValueError, match="multiple"):
        drv.step(1.5e-3)
    with pytest.raises(ValueError, match="max"):
        AxisParams(name="q", min=1.0, max=0.0, max_velocity=1.0, max_acceleration=1.0)


def test_an_external_load_is_in_the_drive_force_where_the_play_is_closed():
    """The world's load f on an axis (set_loads): with the play closed on its side the plant is m dv/dt = u + f - b v,
    so at a constant feed speed v the PID's steady drive force is u = b v - f (closed form; its integrator takes up
    f) and the encoder keeps tracking.  On a stage axis with 0.2 mm of play, after a reversal that opens the play
    against the load, the motor does not feel it: the drive force is the unloaded b v until the play closes again."""
    drv = make_driver()
    gw = JOINT_NAMES.index("guide_wire")
    b = drv.axes[gw].damping
    f, v = -0.02, 0.4e-3
    drv.set_loads({"guide_wire": f})
    for _ in range(3000):
        drv.command(["guide_wire"], [v], drv.time)
        drv.step()
    m = drv.measured()
    assert m["velocity"][gw] == pytest.approx(v, rel=1e-6)
    assert m["effort"][gw] == pytest.approx(b * v - f, rel=1e-6)
    # stage_x: moving +x with a load pushing -x, the carriage trails the motor (play closed on the load's side)
    drv.set_loads({"stage_x": -0.5})
    bx = drv.axes[IX].damping
    for _ in range(1000):
        drv.command(["stage_x"], [1e-3], drv.time)
        drv.step()
    assert drv.measured()["effort"][IX] == pytest.approx(bx * 1e-3 + 0.5, rel=1e-4)
    # reverse: the motor leaves the carriage's face at once, and for 0.2 mm at 1 mm/s it moves free of the load
    efforts = []
    for _ in range(150):
        drv.command(["stage_x"], [-1e-3], drv.time)
        drv.step()
        efforts.append(drv.measured()["effort"][IX])
    # (the integrator still unwinding the 0.5 N it held: within 1 % of the load of the unloaded b v)
    assert abs(efforts[-1] - bx * -1e-3) < 0.01 * 0.5



def test_set_loads_refuses_what_a_driver_would_not_apply():
    drv = make_driver()
    gw = JOINT_NAMES.index("guide_wire")
    for bad, what in (({"wire": 0.01}, "unknown joint"), ({"guide_wire": float("nan")}, "finite"),
                      ({"guide_wire": 2 * drv.axes[gw].force_limit}, "force_limit")):
        with pytest.raises(ValueError, match=what):
            drv.set_loads(bad)
    assert drv.core.load[gw] == 0.0
