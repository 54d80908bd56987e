# Scripted joystick for `make demo`: the stent delivery of seed 000 Fig. 5 / Sec. 6.2 (Fig. 19 a-l).
# Played by ctr_sim.joystick_script.JoystickScript; published as sensor_msgs/Joy on `joy`.
#
# Button/axis map (the teleop node implements it; names usable below instead of indices):
#   axes[0] stage_x       stage x jog (IDLE only)            axes[3] wire_angle    wire angle rate (mode I, ORIENT)
#   axes[1] stage_y       stage y jog (IDLE only)            axes[4] wire_feed     guide-wire feed (mode II, ADVANCE)
#   axes[2] stage_z       stage z jog (IDLE only)            axes[5] stent_pusher  stent pusher rate
#   buttons[0] deadman (held = enabled)   buttons[1] mode IDLE   buttons[2] mode ORIENT   buttons[3] mode ADVANCE
#   buttons[4] auto-orient to the vessel
# Axis values are in [-1, 1]; the teleop scales them to rates (ctr_control/config/teleop.yaml: stage 0.5 mm/s,
# angle 0.1 rad/s, feed 0.5 mm/s, stent 0.5 mm/s at full deflection). Segment k holds on [t_k, t_k + duration).
# Start state: ctr_sim/config/scene.yaml `procedure` (wire retracted to 1.5 mm for the poke, see scene.yaml).
# Tuned in the deterministic harness ctr_sim.closed_loop (tests/test_procedure.py checks that it delivers).
axes_count: 6
buttons_count: 5
segments:
  - {name: idle_start, duration: 0.2, buttons: []}
  # the operator's input (seed 000 Sec. 4.2): x_T read off the image, as a line drawn along the vessel on the
  # microscope view from the hole's side towards where the wire is to advance (what the console's drag does); the
  # scripted operator sends it with SetMode's vessel_direction, through the camera calibration. Until it is set,
  # auto-orient and ADVANCE are refused
  - {name: operator_marks_vessel, duration: 0.3, buttons: [],
     operator: {vessel_line_px: [[409, 262], [626, 137]]}}
  - {name: enable_idle, duration: 0.3, buttons: [deadman, mode_idle]}
  # (a, b) approach the agar surface with the stage (the vessel lies below, -y in the image), then poke slowly
  #     until the operator sees the tip through the wall (`until`: a stiffer wall takes a longer poke; the IDLE
  #     force limit stops a poke that never punctures)
  - {name: approach, duration: 0.8, axes: {stage_y: -0.6}, buttons: [deadman]}
  - {name: poke, duration: 2.9, axes: {stage_y: -0.3}, buttons: [deadman], until: wire_in_vessel}
  # punctured (at ~4.35 s in the harness): a little further through the wall, then back off a little so the
  # wall is not loaded any more than needed
  - {name: poke_through, duration: 0.15, axes: {stage_y: -0.3}, buttons: [deadman]}
  - {name: relieve, duration: 1.3, axes: {stage_y: 0.3}, buttons: [deadman]}
  # seat the tip about 50 um past the hole: mode I turns the wire about the hole, and the tip swings with it by
  # the inserted length x 2 sin(turn / 2) (60 um of it turned by 40 deg gives 41 um); the feed holds it there
  - {name: seat, duration: 0.2, axes: {wire_feed: 0.5}, buttons: [deadman]}
  - {name: settle_in_vessel, duration: 0.3, buttons: [deadman]}
  # (c) mode I: turn the wire parallel to the vessel with the tip held still (auto-orient to x_T)
  - {name: mode_orient, duration: 0.2, buttons: [deadman, mode_orient]}
  # auto-orient (theta_L2 -> x_T within 0.5 deg at <= 0.05 rad/s): turning faster by hand loads the channel wall
  # through the hole up to the 15 mN force hold of mode I (the procedure harness, ctr_sim.closed_loop, shows it)
  - {name: auto_orient_on, duration: 0.2, buttons: [deadman, auto_orient]}
  - {name: orient, duration: 12.0, buttons: [deadman]}
  # (d) mode II: feed the guide wire along the vessel; the stent pusher follows inside the angle tube
  - {name: mode_advance, duration: 0.2, buttons: [deadman, mode_advance]}
  - {name: advance, duration: 10.0, axes: {wire_feed: 0.8, stent_pusher: 0.8}, buttons: [deadman]}
  # (e) push the stent along the wire into the vessel to its target
  #     the operator watches the stent and stops at its target depth (scene.yaml stent.target_depth: `until`)
  - {name: stent_push, duration: 9.0, axes: {stent_pusher: 1.0}, buttons: [deadman], until: stent_at_target}
  - {name: stent_settle, duration: 0.5, buttons: [deadman]}
  # (f) retract the guide wire and the pusher out of the vessel (mode II keeps the tip on the vessel line)
  #     the operator watches the wire's tip on the image and pulls until it is out of the hole (`until`):
  #     how far ADVANCE fed it depends on the holds and the relief, and a tip left in the hole would be dragged
  #     through the tissue by the stage's rise
  - {name: wire_retract, duration: 7.2, axes: {wire_feed: -1.0, stent_pusher: -1.0}, buttons: [deadman],
     until: wire_out_of_vessel}
  - {name: mode_idle, duration: 0.2, buttons: [deadman, mode_idle]}
  # (k) retract the angle tube (in IDLE the wire-angle axis jogs it; its joint limit ends the retraction) with the
  #     wire clear of the tissue: lift off by 1 mm first (0.2 mm of it backlash), so that the tip, swinging back
  #     towards the surface as the tube turns the wire back, does not touch it
  - {name: lift_off, duration: 3.0, axes: {stage_y: 0.8}, buttons: [deadman]}
  - {name: retract_angle_tube, duration: 8.0, axes: {wire_angle: -1.0}, buttons: [deadman]}
  # (l) raise the robot away from the eye
  - {name: raise_stage, duration: 1.0, axes: {stage_y: 0.8}, buttons: [deadman]}
  - {name: release, duration: 0.5, buttons: []}
