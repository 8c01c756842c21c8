"""Offline replay of trial logs: the trial's series rebuilt from its MCAP log, its metrics by
the trial's own definitions (:mod:`nao_lab.trial.metrics`), the paper's figures, and reports
that set several trials side by side."""
