# Defaults of ctr_vision's vision_node (ctr_vision/vision_node.py). SI units: metres, radians, seconds, hertz.
# The calibration describes the WORLD frame W (the microscope is fixed to the world); frame O is placed in each
# image from the stage encoder position. Keep it equal to the simulated microscope (ctr_sim/config/microscope.yaml).
vision_node:
  ros__parameters:
    joints_topic: measured_js       # or the simulated driver's 100 Hz measured_js/throttled
    worker_realtime_priority: 0     # SCHED_FIFO priority of the processing thread (suite.yaml: 5); 0 = normal
    rate_hz: 0.0             # [Hz] 0 = every frame on arrival (the camera sets the rate); > 0 caps the rate
    opencv_threads: 1        # [count] cv2.setNumThreads; 1 = the frame's work on this node's thread (0 = one per core)
    overlay_every: 1         # publish guidewire/overlay every N observations; 0 = off
    pixel_size_m: 20.0e-6    # [m/px]
    origin_u_px: 80.0        # [px] column of W's origin (frame O at zero stage)
    origin_v_px: 380.0       # [px] row of W's origin
    rotation_rad: 0.0        # [rad] angle of x_O in the picture, counter-clockwise as seen
    max_image_age_s: 0.5     # [s] older images are dropped
    joint_max_gap_s: 0.1     # [s] largest gap between an image stamp and the measured_js placing O
    max_joint_age_s: 0.5     # [s] older measured_js are dropped
    wire_diameter_m: 70.0e-6 # [m] robot.yaml wire_diameter
    stent_diameter_m: 0.2e-3 # [m] largest object riding on the wire
    load_in_vessel: any      # any | transverse: in ORIENT/ADVANCE (controller/state) no axial load in the shape fit
