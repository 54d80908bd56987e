# Scripted joystick for `make demo`: the stent delivery of seed 000 Fig. 5 / Sec. 6.2 (Fig. 19 a-l).
# Played by ctr_sim.joystick_script.JoystickScript; published as sensor_msgs/Joy on `joy`.
#
# Button/axis map (the teleop node implements it; names usable below instead of indices):
#   axes[0] stage_x       stage x jog (IDLE only)            axes[3] wire_angle    wire angle rate (mode I, ORIENT)
#   axes[1] stage_y       stage y jog (IDLE only)            axes[4] wire_feed     guide-wire feed (mode II, ADVANCE)
#   axes[2] stage_z       stage z jog (IDLE only)            axes[5] stent_pusher  stent pusher rate
#   buttons[0] deadman (held = enabled)   buttons[1] mode IDLE   buttons[2] mode ORIENT   buttons[3] mode ADVANCE
#   buttons[4] auto-orient to the vessel
# Axis values are in [-1, 1]; the teleop scales them to rates. Segment k holds on [t_k, t_k + duration).
# Timings are a first guess; they will be tuned once the closed loop runs.
axes_count: 6
buttons_count: 5
segments:
  - {name: idle_start, duration: 1.0, buttons: []}
  - {name: enable_idle, duration: 0.5, buttons: [deadman, mode_idle]}
  # approach the tissue surface with the stage (the vessel lies below, -y in the image), then poke slowly
  - {name: approach, duration: 3.0, axes: {stage_y: -0.8}, buttons: [deadman]}
  - {name: poke, duration: 3.0, axes: {stage_y: -0.3}, axes_end: {stage_y: -0.2}, buttons: [deadman]}
  - {name: settle_in_vessel, duration: 0.5, buttons: [deadman]}
  # mode I: orient the wire towards the vessel direction, tip held still
  - {name: mode_orient, duration: 0.3, buttons: [deadman, mode_orient]}
  - {name: auto_orient, duration: 0.3, buttons: [deadman, auto_orient]}
  - {name: orient_ramp_up, duration: 0.5, axes: {wire_angle: 0.0}, axes_end: {wire_angle: 0.6}, buttons: [deadman]}
  - {name: orient, duration: 3.0, axes: {wire_angle: 0.6}, buttons: [deadman]}
  - {name: orient_ramp_down, duration: 0.5, axes: {wire_angle: 0.6}, axes_end: {wire_angle: 0.0}, buttons: [deadman]}
  # mode II: advance the guide wire along the vessel
  - {name: mode_advance, duration: 0.3, buttons: [deadman, mode_advance]}
  - {name: advance, duration: 4.0, axes: {wire_feed: 0.5}, buttons: [deadman]}
  - {name: advance_stop, duration: 0.5, buttons: [deadman]}
  # push the stent off the pusher into the vessel, then pull the pusher back
  - {name: stent_push, duration: 4.0, axes: {stent_pusher: 0.6}, buttons: [deadman]}
  - {name: stent_pusher_retract, duration: 3.0, axes: {stent_pusher: -0.6}, buttons: [deadman]}
  # retract: wire back (mode II), then IDLE and raise the stage
  - {name: wire_retract, duration: 4.0, axes: {wire_feed: -0.5}, buttons: [deadman]}
  - {name: mode_idle, duration: 0.3, buttons: [deadman, mode_idle]}
  - {name: raise_stage, duration: 3.0, axes: {stage_y: 0.8}, buttons: [deadman]}
  - {name: release, duration: 1.0, buttons: []}
