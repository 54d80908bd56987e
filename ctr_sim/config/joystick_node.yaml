# Defaults of ctr_sim joystick_node (scripted sensor_msgs/Joy on `joy`). SI units: s, Hz.
joystick:
  ros__parameters:
    script: ""                   # '' = share/ctr_sim/config/demo_joystick.yaml (ctr_sim.joystick_script format)
    rate_hz: 50.0                # [Hz]
    start_delay_s: 0.0           # [s] wait after start-up before the script's t = 0
    loop: false                  # restart the script at its end
    exit_when_done: false        # exit with code 0 after the script's end (one all-released Joy is sent first)
    watch_controller: false      # keep the script's time from controller/state (WatchfulPlayer): wait while held
    hold_reasons: ["force sensing lost", "observation stale"]   # controller/state reasons (prefixes) to wait for
    recover_from_fault: false    # with watch_controller: reset a FAULT and enter the script's mode again
    confirm_modes: false         # with watch_controller: after a mode press, wait until the controller shows it
    scene_yaml: ""               # '' = share/ctr_sim/config/scene.yaml (stent target for `until: stent_at_target`)
    max_pause_s: 60.0            # [s] the longest the script's clock stops in all
    give_up: true                # then, if it would stop again: release everything and end the script
    pixel_size_m: 20.0e-6        # [m/px] the microscope's calibration, for the script's operator lines (px -> x_T)
    origin_u_px: 80.0            # [px] image column of the world origin W
    origin_v_px: 380.0           # [px] image row of the world origin W
    rotation_rad: 0.0            # [rad] angle of x_W in the picture, counter-clockwise as seen
