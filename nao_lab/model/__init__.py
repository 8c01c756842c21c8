"""The NAO robot model: parameter table, URDF generation and the pinocchio wrapper."""
