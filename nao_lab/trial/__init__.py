"""Trials: the runner, the safety envelope, metrics, reports, the simulation runner, benchmarks.

The MCAP recorder, the log schemas and the reader are :mod:`nao_lab.log`.
"""
