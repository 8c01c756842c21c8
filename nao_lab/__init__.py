"""nao-lab: global-position tracking walking experiments for the NAO humanoid.

The package follows the paper "Global-Position Tracking Control of a Fully Actuated NAO
Bipedal Walking Robot": the model (Section II), the outputs and desired trajectories
(Section III.A), the IK-adapted position controller (Section IV.C) and the experiment
(Section V).
"""

__version__ = "0.1.0"
