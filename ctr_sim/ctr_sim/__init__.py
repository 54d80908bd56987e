"""ctr_sim: simulated XYZ stage and tube actuators, microscope renderer with ground truth, tissue contact, scripted
joystick; their nodes and the bringup."""
