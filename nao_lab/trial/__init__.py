"""Trials: the runner, the safety envelope, the MCAP recorder and reader, metrics, reports."""
