"""ctr_control: mode I / mode II resolved-rate control, teleop mapping and safety supervisor; the 1 kHz
controller and teleop nodes."""
