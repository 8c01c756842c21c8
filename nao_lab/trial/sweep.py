"""Robustness sweeps: many simulated trials over a grid or a seeded sample of config values.

A sweep parameter is a config field by its dotted path (``controller.servo_lead_s``,
``trial.seed``, ``mock.step_shortfall``, ``gait``, ``trajectory.speed_m_s``) with a list of
values. Each trial is the base config with one value of every parameter, run in simulated
time without a dashboard or a log (:func:`nao_lab.trial.factory.build_trial` and the
runner), on a local process pool or a Dask cluster; each gives one row: its parameters, the
trial's metrics (:mod:`nao_lab.trial.metrics`) and how it ended.
"""

from __future__ import annotations

import csv
import difflib
import itertools
import json
import math
import multiprocessing
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from nao_lab.config import default_config_path, load_config, resolve_gait
from nao_lab.errors import ConfigError, MissingDependencyError
from nao_lab.trial.factory import ROBOTS, build_trial
from nao_lab.yaml_io import read_yaml

#: Config fields that hold paths, relative to the config file that writes them.
PATH_FIELDS = (("gait",), ("vision", "calibration"), ("vision", "feet"), ("vision", "layout"))
#: The metric a sweep's summary and figure describe.
ERROR_METRIC = "rms_x_error_m"
#: The file a trial's config is written to, in a directory of the sweep's own, to be loaded.
_TRIAL_CONFIG = "sweep_trial.yaml"
#: What a config dump holds at a field it does not have.
_MISSING = object()


@dataclass(frozen=True)
class SweepParameter:
    """One swept config field.

    Attributes:
        name: Dotted path of the field in the config (``controller.servo_lead_s``).
        values: The values it takes.
    """

    name: str
    values: tuple


def _parse_value(text: str) -> object:
    return yaml.safe_load(text) if text.strip() else text


def parse_parameter(spec: str) -> SweepParameter:
    """``name=v1,v2,...`` or ``name=A..B`` (the integers A to B, inclusive).

    Raises:
        ConfigError: The spec has no '=', no values, or a bad range.
    """
    name, sep, values_text = spec.partition("=")
    name = name.strip()
    if not sep or not name or not values_text.strip():
        raise ConfigError(f"a sweep parameter is NAME=V1,V2 or NAME=A..B, got '{spec}'", field="--param")
    if ".." in values_text:
        low, _, high = values_text.partition("..")
        try:
            first, last = int(low), int(high)
        except ValueError:
            raise ConfigError(f"a range A..B needs integers, got '{values_text}'", field="--param") from None
        if last < first:
            raise ConfigError(f"the range {values_text} is empty", field="--param")
        return SweepParameter(name, tuple(range(first, last + 1)))
    return SweepParameter(name, tuple(_parse_value(v) for v in values_text.split(",")))


def grid(parameters: Sequence[SweepParameter]) -> list[dict[str, object]]:
    """Every combination of the parameters' values, the last parameter varying fastest."""
    names = [p.name for p in parameters]
    return [dict(zip(names, combination)) for combination in itertools.product(*(p.values for p in parameters))]


def sample(parameters: Sequence[SweepParameter], count: int, seed: int) -> list[dict[str, object]]:
    """``count`` combinations, each value drawn uniformly from its parameter's list, seeded."""
    rng = np.random.default_rng(seed)
    return [{p.name: p.values[int(rng.integers(len(p.values)))] for p in parameters} for _ in range(count)]


def base_config(path: str | Path | None) -> dict:
    """The config file as a mapping whose path fields are absolute (so it can be written elsewhere).

    Raises:
        ConfigError: The file is missing, not YAML or not a mapping.
    """
    path = default_config_path() if path is None else Path(path)
    raw = read_yaml(path, "config file") or {}
    if not isinstance(raw, dict):
        raise ConfigError("a config file must be a mapping", path=path)
    for field_path in PATH_FIELDS:
        section = raw
        for key in field_path[:-1]:
            section = section.get(key) if isinstance(section, dict) else None
        value = section.get(field_path[-1]) if isinstance(section, dict) else None
        if isinstance(value, str) and field_path == ("gait",):
            section["gait"] = str(resolve_gait(value, relative_to=path.parent).resolve())  # a file beside the config, or a library gait's name
        elif isinstance(value, str) and not Path(value).expanduser().is_absolute():
            section[field_path[-1]] = str((path.parent / Path(value).expanduser()).resolve())
    return raw


def with_values(raw: dict, values: dict[str, object]) -> dict:
    """A copy of the config mapping with each dotted field set to its value.

    A relative ``gait`` value is taken from the current directory (where the user typed it).
    """
    out = json.loads(json.dumps(raw))
    for name, value in values.items():
        keys = name.split(".")
        if keys == ["gait"] and isinstance(value, str):
            value = str(resolve_gait(value).resolve())  # a file from here, or a library gait's name
        section = out
        for key in keys[:-1]:
            section = section.setdefault(key, {})
            if not isinstance(section, dict):
                raise ConfigError(f"'{key}' is not a section", field=name)
        section[keys[-1]] = value
    return out


@dataclass(frozen=True)
class SweepTrial:
    """One trial of a sweep, ready to send to a worker.

    Attributes:
        index: Its row number.
        values: The swept fields' values.
        config: The whole config mapping (absolute paths).
        robot: The simulated robot ("kinematic" or "mujoco").
        duration_s: Simulated trial length [s].
    """

    index: int
    values: dict
    config: dict
    robot: str
    duration_s: float


def plan_trials(
    config_path: str | Path | None,
    combinations: Sequence[dict[str, object]],
    robot: str = "kinematic",
    duration_s: float = 10.0,
) -> list[SweepTrial]:
    """The sweep's trials, each value checked by loading its config once.

    Raises:
        ConfigError: The robot is not simulated, the base config is invalid, or a value is
            (naming the --param as the user wrote it, and a misspelt field's closest).
    """
    if robot not in ROBOTS or robot == "naoqi":
        raise ConfigError(f"a sweep runs simulated robots: kinematic or mujoco, got '{robot}'", field="--robot")
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"the trial duration must be positive, got {duration_s}", field="--duration")
    raw = base_config(config_path)
    base = load_config(config_path)  # a bad base config is named as the user's own file
    checked: set[tuple[str, str]] = set()
    with tempfile.TemporaryDirectory() as directory:
        for values in combinations:
            for name, value in values.items():
                if (name, repr(value)) not in checked:
                    try:
                        _load(with_values(raw, {name: value}), Path(directory))
                    except ConfigError as error:
                        raise _parameter_error(name, value, error, Path(directory), base.config.model_dump()) from None
                    checked.add((name, repr(value)))
    return [SweepTrial(i, dict(values), with_values(raw, values), robot, duration_s) for i, values in enumerate(combinations)]


def _load(raw: dict, directory: Path):
    path = directory / _TRIAL_CONFIG
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return load_config(path)


def _parameter_error(name: str, value: object, error: ConfigError, directory: Path, base: dict) -> ConfigError:
    """``error`` of the config with ``name`` set to ``value``, told in the words of the user's
    ``--param``: its field and value, not the file the sweep wrote to check them; a field the
    ``base`` config (its dump) does not have gets the closest one that it has."""
    where = f"--param {name}={value}"
    parent, _, key = name.rpartition(".")
    section = _dump_value(base, parent)
    if isinstance(section, dict):  # a misspelt field of a section (trial.sed): its section's closest, as the config's check finds it
        close = [] if key in section else [(f"{parent}." if parent else "") + c for c in difflib.get_close_matches(key, list(section), n=1, cutoff=0.6)]
    elif section is None:  # below a section the base leaves unset (mujoco.push: null) the config's check decides
        close = []
    else:  # a misspelt section (trail.seed) or a field taken for one (trial.seed.x): the whole name's closest
        close = difflib.get_close_matches(name, list(_field_names(base)), n=1, cutoff=0.8)
    if close:
        return ConfigError(f"{where}: unknown field '{name}'; did you mean '{close[0]}'?")
    if error.path not in (None, directory / _TRIAL_CONFIG):
        return ConfigError(f"{where}: {error}")  # a file of the user's (a gait): named as it is
    at = "" if error.field in (None, name) else f"field '{error.field}': "
    return ConfigError(f"{where}: {at}{error.reason}")


def _dump_value(dump: dict, dotted: str) -> object:
    """The value of the dotted field (the whole dump for "") in a config dump, or :data:`_MISSING`."""
    value: object = dump
    for key in filter(None, dotted.split(".")):
        if not isinstance(value, dict) or key not in value:
            return _MISSING
        value = value[key]
    return value


def _field_names(section: dict, prefix: str = "") -> Iterator[str]:
    """The dotted name of every field and section of a config dump."""
    for key, value in section.items():
        yield prefix + key
        if isinstance(value, dict):
            yield from _field_names(value, f"{prefix}{key}.")


def _row_head(trial: SweepTrial) -> dict:
    """What every row of a trial starts with: its index, parameters, robot and length."""
    return {"index": trial.index, **trial.values, "robot": trial.robot, "planned_duration_s": trial.duration_s}


def run_trial_row(trial: SweepTrial) -> dict:
    """Run one trial in simulated time and return its row (parameters, metrics, how it ended).

    An error a trial raises is its row's ``error``, so that one bad combination does not end
    the sweep.
    """
    began = time.perf_counter()
    row = _row_head(trial)
    try:
        with tempfile.TemporaryDirectory() as directory:
            loaded = _load(trial.config, Path(directory))
            parts = build_trial(loaded, robot_name=trial.robot, duration_s=trial.duration_s, realtime=False)
            with parts.robot, parts.vision:
                result = parts.runner.run()
        row["gait_name"] = loaded.gait.name
        row.update({k: v for k, v in result.metrics.items() if v is None or isinstance(v, (bool, int, float, str))})
        row["error"] = None
    # the worker's boundary: whatever one trial raises is reported in its row
    except Exception as error:
        row.update(aborted=True, abort_reason="error", error=f"{type(error).__name__}: {error}")
    # a row succeeds when it walked to its end (no abort: a stall is one) and stood at the end
    row["success"] = not row.get("aborted", True) and row["error"] is None and row.get("stop_confirmed") is not False
    row["wall_s"] = time.perf_counter() - began
    return row


def _spawning_pool(workers: int) -> ProcessPoolExecutor:
    # spawn, not fork: a forked worker would inherit the parent's threads and MuJoCo state
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def _run_on_pool(trials: Sequence[SweepTrial], workers: int, on_row: Callable[[dict], None], run: Callable[[SweepTrial], dict] = run_trial_row) -> list[dict]:
    """Run the trials on local processes, at most ``workers`` in flight.

    A worker that dies (a native crash in a simulator or a detector, the kernel's OOM killer)
    breaks the pool and every trial in flight in it. The rows already done are kept; each
    trial that was in flight runs again alone, so that the one that takes its worker down is
    found and gets a row saying so, and a new pool takes the rest.
    """
    pending = list(trials)
    rows: list[dict] = []

    def add(row: dict) -> None:
        rows.append(row)
        on_row(row)

    while pending:
        in_flight: dict = {}
        broken = False
        with _spawning_pool(workers) as pool:
            while (pending or in_flight) and not broken:
                while pending and len(in_flight) < workers:
                    trial = pending.pop(0)
                    in_flight[pool.submit(run, trial)] = trial
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        row = future.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    add(row)
                    del in_flight[future]
        for trial in in_flight.values():
            add(_run_alone(trial, run))
    return rows


def _run_alone(trial: SweepTrial, run: Callable[[SweepTrial], dict]) -> dict:
    """A trial that was in flight when its pool broke, run again in a pool of its own."""
    with _spawning_pool(1) as pool:
        try:
            return pool.submit(run, trial).result()
        except BrokenProcessPool:
            message = "its worker process died twice, the second time running it alone (a crash outside Python)"
            return dict(_row_head(trial), aborted=True, abort_reason="worker_crashed", error=message, success=False, wall_s=0.0)


def _run_on_dask(trials: Sequence[SweepTrial], address: str, on_row: Callable[[dict], None]) -> list[dict]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise MissingDependencyError("distributed", "pip install 'nao-lab[dask]'") from None
    try:
        client = Client(address, timeout=10)
    except OSError as error:
        raise ConfigError(f"cannot reach the Dask scheduler at {address}: {error}; is it running?", field="--dask") from None
    with client:
        futures = client.map(run_trial_row, trials, pure=False)
        rows = []
        for future in dask_completed(futures):
            rows.append(future.result())
            on_row(rows[-1])
    return rows


def run_sweep(
    trials: Sequence[SweepTrial],
    workers: int | None = None,
    dask_address: str | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run every trial, on ``workers`` local processes (default: one per core) or a Dask cluster.

    Returns:
        One row per trial, ordered by index.
    """
    callback = on_row or (lambda row: None)
    if dask_address:
        rows = _run_on_dask(trials, dask_address, callback)
    else:
        count = workers or multiprocessing.cpu_count()
        if count < 1:
            raise ConfigError(f"--workers must be >= 1, got {count}", field="--workers")
        rows = _run_on_pool(trials, min(count, max(len(trials), 1)), callback)
    return sorted(rows, key=lambda row: row["index"])


def _distribution(values: Iterable[float]) -> dict[str, float | None]:
    array = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if array.size == 0:
        return {"count": 0, "mean": None, "min": None, "median": None, "p90": None, "max": None}
    return {
        "count": int(array.size),
        "mean": float(array.mean()),
        "min": float(array.min()),
        "median": float(np.median(array)),
        "p90": float(np.percentile(array, 90)),
        "max": float(array.max()),
    }


def summarise(rows: Sequence[dict], parameter_names: Sequence[str]) -> dict:
    """Success rate and the distribution of the x error, overall and for each value of each parameter."""

    def block(subset: Sequence[dict]) -> dict:
        successes = sum(1 for row in subset if row["success"])
        reasons: dict[str, int] = {}
        for row in subset:
            if not row["success"]:
                reason = str(row.get("abort_reason"))
                reasons[reason] = reasons.get(reason, 0) + 1
        return {
            "trials": len(subset),
            "succeeded": successes,
            "success_rate": successes / len(subset) if subset else None,
            "failures": reasons,
            ERROR_METRIC: _distribution(row.get(ERROR_METRIC) for row in subset),
        }

    by_parameter = {}
    for name in parameter_names:
        values = sorted({repr(row[name]) for row in rows})
        by_parameter[name] = {value: block([row for row in rows if repr(row[name]) == value]) for value in values}
    return {**block(rows), "by_parameter": by_parameter}


def write_rows(rows: Sequence[dict], csv_path: Path, json_path: Path, summary: dict) -> None:
    """One CSV row per trial, and a JSON file with the rows and the summary."""
    columns: list[str] = []
    for row in rows:
        columns.extend(key for key in row if key not in columns)
    with open(csv_path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    json_path.write_text(json.dumps({"summary": summary, "rows": list(rows)}, indent=2, default=float))


def plot_sweep(rows: Sequence[dict], parameter_names: Sequence[str], path: Path) -> Path:
    """The x error of every trial against the first parameter (failed trials marked), and its histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = parameter_names[0] if parameter_names else "index"
    labels = sorted({repr(row[name]) for row in rows})
    figure, (strip, histogram) = plt.subplots(1, 2, figsize=(10, 4))
    for success, marker, label in ((True, "o", "completed"), (False, "x", "aborted / error")):
        points = [(labels.index(repr(row[name])), row.get(ERROR_METRIC)) for row in rows if row["success"] == success]
        points = [(x, y * 1000) for x, y in points if y is not None]
        if points:
            xs, ys = zip(*points)
            strip.scatter(xs, ys, marker=marker, label=label)
    strip.set_xticks(range(len(labels)), labels, rotation=30)
    strip.set_xlabel(name)
    strip.set_ylabel("rms x_b - x_d [mm]")
    strip.legend()
    errors = [row[ERROR_METRIC] * 1000 for row in rows if row.get(ERROR_METRIC) is not None]
    histogram.hist(errors, bins=max(5, min(30, len(errors))))
    histogram.set_xlabel("rms x_b - x_d [mm]")
    histogram.set_ylabel("trials")
    successes = sum(1 for row in rows if row["success"])
    figure.suptitle(f"sweep: {successes}/{len(rows)} trials completed")
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path
