"""Gaits: Bezier outputs f(s), x_d(t) profiles, gait files and feasibility checks."""
