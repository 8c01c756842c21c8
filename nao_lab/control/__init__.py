"""Control: outputs h_c, phase θ and s, desired h_d, IK and the IK-adapted position controller."""
