# ctr_control teleop: joystick (sensor_msgs/Joy) -> ctr_msgs/OperatorCommand.  SI units.
# axes[0..2] stage x/y/z jog, axes[3] wire angle rate, axes[4] wire feed, axes[5] stent pusher;
# buttons[0] deadman, [1] IDLE, [2] ORIENT, [3] ADVANCE, [4] auto-orient toggle.
teleop:
  stage_scale: 0.5e-3     # [m/s] stage jog at full deflection (robot.yaml stage max_velocity 2 mm/s)
  angle_scale: 0.1        # [rad/s] wire angle rate at full deflection (angle tube 1 mm/s / r_I 9.55 mm = 0.105 rad/s)
  feed_scale: 0.5e-3      # [m/s] guide-wire feed at full deflection
  stent_scale: 0.5e-3     # [m/s] stent-pusher rate at full deflection
  deadzone: 0.05          # [-] fraction of full deflection ignored around zero
  timeout: 0.1            # [s] joystick silent this long -> zero command (the controller's own limit is 100 ms)
