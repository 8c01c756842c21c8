"""Names and order of the paper's controlled outputs h_c (Section III.A).

Kept beside the model so that gaits (which describe f(s), all outputs but x_b) and the
controller (which computes h_c) share one definition. The meaning and frame of each output
is documented in :mod:`nao_lab.control.outputs`.
"""

from __future__ import annotations

from nao_lab.model.joints import UPPER_JOINTS

OUTPUT_NAMES: tuple[str, ...] = (
    "x_b",
    "y_b",
    "z_b",
    "roll_b",
    "pitch_b",
    "x_sw",
    "y_sw",
    "z_sw",
    "roll_sw",
    "pitch_sw",
    "yaw_sw",
) + tuple(f"q_{name}" for name in UPPER_JOINTS)

#: Number of outputs (the paper's m = 23).
N_OUTPUTS = len(OUTPUT_NAMES)
#: Outputs driven by the leg joints (all but q_upper).
N_LEG_OUTPUTS = 11
#: Names of f(s): every output but x_b, which x_d(t) drives (Eq. 10).
F_NAMES: tuple[str, ...] = OUTPUT_NAMES[1:]
