# Simulated stage + tube-actuator driver (ctr_sim.axes.StageDriverModel). SI units: kg, N s/m, N, rad/s, m, s.
# Joint limits (position, velocity, acceleration) come from ctr_kinematics/config/robot.yaml `joints`, not from here.
# Plant per axis: m dv/dt = u - b v (motor + screw + carriage lumped), |u| <= force_limit; PID at 1 kHz on the
# encoder; kp/ki/kd left out = pole placement with a triple closed-loop pole at -bandwidth
# (Kp = 3 m w^2 [N/m], Ki = m w^3 [N/(m s)], Kd = 3 m w - b [N s/m]).
# Backlash: dead-band width between encoder and carriage (seed 000 Sec. 6.1: Velmex slides, "up to 0.2 mm").
command_timeout: 0.05          # [s] stop (decelerate at max_acceleration, hold) when servo_jv goes silent
axes:
  default:                     # the three coaxial tube actuators
    mass: 0.1                  # [kg]
    damping: 5.0               # [N s/m]
    force_limit: 10.0          # [N]
    bandwidth: 100.0           # [rad/s]
    backlash: 0.0              # [m]
  stage_default:               # Velmex Unislide XYZ slides
    mass: 0.5
    damping: 20.0
    force_limit: 50.0
    bandwidth: 100.0
    backlash: 0.2e-3
