"""nao-lab: global-position tracking walking experiments for the NAO humanoid.

The package follows the paper "Global-Position Tracking Control of a Fully Actuated NAO
Bipedal Walking Robot": the model (Section II), the outputs and desired trajectories
(Section III.A), the IK-adapted position controller (Section IV.C) and the experiment
(Section V).
"""

__version__ = "0.1.0"

# qi 3.1.5 and pinocchio's collision library (coal) ship conflicting native libraries: when
# coal loads first, qi's error paths break (a refused connection never completes, a failed
# listen reports std::bad_alloc) and a qi call in flight when the peer dies can crash the
# process. Loaded first, qi is sound, so when it is installed it loads here, before any of
# our modules imports pinocchio. The NAOqi adapter still imports it through
# nao_lab.naoqi.qi_sdk.load_qi, which gives the install hint when it is missing.
try:
    import qi  # noqa: F401
except ImportError:
    pass
