"""Tracking error, kinematic laws (conventional and bioinspired backstepping) and torque law."""
