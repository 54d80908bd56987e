# Defaults of ctr_kinematics' jacobian_node (ctr_kinematics/jacobian_node.py). SI units: seconds, hertz.
jacobian_node:
  ros__parameters:
    joints_topic: measured_js       # or the simulated driver's 100 Hz measured_js/throttled
    robot_yaml: ""                 # '' = share/ctr_kinematics/config/robot.yaml
    assumption: frozen_shape       # frozen_shape (seed 000) | constant_force (needs force/estimate)
    max_observation_age_s: 0.5     # [s] older observations are dropped
    max_joint_age_s: 0.5           # [s] older measured_js are dropped
    joint_max_gap_s: 0.1           # [s] largest gap between the observation stamp and the joints used
    max_force_age_s: 0.5           # [s] constant_force: newest valid force/estimate may be this old
    model_rate_hz: 0.0             # [Hz] model-only Jacobian on kinematics/jacobian_model; 0 = off
    observation_timeout_s: 0.5     # [s] the model-only Jacobian is published only without a newer observation
