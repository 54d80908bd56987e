# Defaults of ctr_sim microscope_node (world model + simulated microscope). SI units: m, rad, s, Hz; pixels [px].
# The calibration parameters below are the camera's (fixed to the world W); give the vision node the same ones
# (it shifts its origin by the stage ENCODER position of measured_js). Unset ones default to microscope.yaml.
microscope:
  ros__parameters:
    robot_yaml: ""               # '' = share/ctr_kinematics/config/robot.yaml
    scene_yaml: ""               # '' = share/ctr_sim/config/scene_rod.yaml (tissue, vessel, puncture; frame W; the
                                 # independent world; scene_elastica.yaml: the same on the elastica World)
    microscope_yaml: ""          # '' = share/ctr_sim/config/microscope.yaml (levels, defects, camera defaults)
    width_px: 640                # [px]
    height_px: 480               # [px]
    pixel_size_m: 20.0e-6        # [m/px]
    origin_u_px: 80.0            # [px] column of the world origin W
    origin_v_px: 380.0           # [px] row of the world origin W
    rotation_rad: 0.0            # [rad] angle of x_W in the picture, counter-clockwise as seen
    frame_rate_hz: 10.0          # [Hz] microscope/image_raw (seed 000 Sec. 6.1), at most 30
    worker_realtime_priority: 0  # SCHED_FIFO priority of the render thread (suite.yaml: 5); 0 = normal
    world_rate_hz: 100.0         # [Hz] world update and sim/ground_truth
    opencv_threads: 1            # [count] cv2.setNumThreads; 1 = the render on the camera thread (0 = one per core)
    seed: 0                      # every random image feature (stains, illumination, texture, per-frame noise)
    max_joint_age_s: 0.5         # [s] older sim/true_js is dropped as stale
