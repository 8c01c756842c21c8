"""The paper's full-order hybrid model (Section II) and its integrator."""
