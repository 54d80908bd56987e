"""ctr_kinematics: large-deflection beam mechanics, stenting-robot kinematics and Jacobians, torsional CTR model,
arc inverse kinematics; the Jacobian node."""
