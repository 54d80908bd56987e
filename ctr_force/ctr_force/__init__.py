"""ctr_force: Tip-force sensing by inverse kinetostatics of the guide wire; the force node."""
