"""Estimation: the base position p_b from the stance sole pose and the kinematics."""
