"""Paper-style figures (Fig. 2, Fig. 4): x_b and x_d over time, the tracking error, and the
footholds against the path."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nao_lab.trial.metrics import Foothold

#: The file formats of :func:`plot_x_tracking` and :func:`plot_footholds`.
FIGURE_FORMATS = ("png", "svg")
_FOOT_MARKERS = {"left": "^", "right": "v"}
#: Columns of a legend below the axes: two of a trial's name and mode fit 8 in at 8 pt.
_LEGEND_COLUMNS = 2
#: Height of one row of such a legend [in].
_LEGEND_ROW_IN = 0.2


@dataclass(frozen=True)
class TrackedRun:
    """One run to draw, on its own time axis.

    Attributes:
        label: Its legend label (a trial's name and mode).
        times_s: Sample times [s since its start].
        x_base_m: x_b(t) [m].
        x_desired_m: x_d(t) [m].
        footholds: Where its feet landed.
        y_base_m: y_b(t) [m], to draw the base's path, or None.
    """

    label: str
    times_s: np.ndarray
    x_base_m: np.ndarray
    x_desired_m: np.ndarray
    footholds: list[Foothold] = field(default_factory=list)
    y_base_m: np.ndarray | None = None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # files only: never needs a display
    import matplotlib.pyplot as plt

    return plt


def _save(figure, plt, stem: str | Path, formats: Sequence[str]) -> list[Path]:
    """Write ``figure`` as ``stem.<format>`` for each format, then close it."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix in formats:
        path = stem.with_name(f"{stem.name}.{suffix}")
        figure.savefig(path, dpi=110)
        paths.append(path)
    plt.close(figure)
    return paths


def _legend_height_in(entries: int) -> float:
    """What a legend of ``entries`` below the axes adds to a figure's height [in]: the figure
    grows with the trials instead of the axes shrinking into a strip."""
    return _LEGEND_ROW_IN * math.ceil(entries / _LEGEND_COLUMNS)


def _legend_below(figure, handles: list) -> None:
    """The figure's one legend, outside the axes and below them, where it covers no curve and
    constrained layout makes room for it."""
    figure.legend(handles=handles, loc="outside lower center", ncol=_LEGEND_COLUMNS, fontsize=8, frameon=False)


def plot_x_tracking(stem: str | Path, runs: Sequence[TrackedRun], title: str = "", formats: Sequence[str] = FIGURE_FORMATS) -> list[Path]:
    """Fig. 2a / Fig. 4: x_b and x_d(t) against t, and the error x_b - x_d [mm] below.

    Args:
        stem: Output path without its suffix; one file per format is written.
        runs: The runs (one trial, or several overlaid).
        title: Figure title.
        formats: File formats, e.g. ("png", "svg").

    Returns:
        The written paths.
    """
    plt = _pyplot()
    from matplotlib.lines import Line2D

    figure, (ax_x, ax_error) = plt.subplots(
        2, 1, figsize=(8, 6.5 + _legend_height_in(len(runs) + 2)), sharex=True, layout="constrained", gridspec_kw={"height_ratios": [3, 2]}
    )
    one = len(runs) == 1
    for i, run in enumerate(runs):
        color = f"C{i}"
        ax_x.plot(run.times_s, run.x_desired_m, "--", color="k" if one else color, linewidth=1.2)
        ax_x.plot(run.times_s, run.x_base_m, color=color, linewidth=1.2)
        ax_error.plot(run.times_s, 1e3 * (np.asarray(run.x_base_m) - np.asarray(run.x_desired_m)), color=color, linewidth=1.0)
    ax_x.set_ylabel("position along $X_W$ [m]")
    ax_x.set_title("(a) global-position tracking of $x_d(t)$")
    ax_x.grid(alpha=0.3)
    ax_error.axhline(0.0, color="k", linewidth=0.8)
    ax_error.set_xlabel("t [s]")
    ax_error.set_ylabel("$x_b - x_d$ [mm]")
    ax_error.grid(alpha=0.3)
    # line styles once, then one colour per run: 2 + N entries, not 3N over the curves
    handles = [Line2D([], [], color="k", linestyle="--", label="$x_d(t)$"), Line2D([], [], color="k", label="$x_b(t)$")]
    handles += [Line2D([], [], color=f"C{i}", label=run.label) for i, run in enumerate(runs)]
    _legend_below(figure, handles)
    if title:
        figure.suptitle(title)
    return _save(figure, plt, stem, formats)


def plot_footholds(
    stem: str | Path, runs: Sequence[TrackedRun], nominal_foot_y_m: dict[str, float], title: str = "", formats: Sequence[str] = FIGURE_FORMATS
) -> list[Path]:
    """Fig. 2b: each landing's (x, y), left and right marked, against the planned path
    (Y_W = 0 along X_W) and the nominal foot lines.

    Args:
        stem: Output path without its suffix; one file per format is written.
        runs: The runs (one trial, or several overlaid).
        nominal_foot_y_m: Nominal lateral foothold per side [m].
        title: Figure title.
        formats: File formats, e.g. ("png", "svg").

    Returns:
        The written paths.
    """
    plt = _pyplot()
    from matplotlib.lines import Line2D

    figure, ax = plt.subplots(figsize=(8, 5.5 + _legend_height_in(len(runs) + 4)), layout="constrained")
    ax.axhline(0.0, color="k", linestyle="--", linewidth=1.2)
    for side in ("left", "right"):
        ax.axhline(nominal_foot_y_m[side], color="0.5", linestyle=":", linewidth=1.0)
    for i, run in enumerate(runs):
        color = f"C{i}"
        if run.y_base_m is not None:
            ax.plot(run.x_base_m, run.y_base_m, color=color, linewidth=0.8, alpha=0.5)
        for side in ("left", "right"):
            feet = [f for f in run.footholds if f.side == side]
            if feet:
                ax.plot([f.x_m for f in feet], [f.y_m for f in feet], _FOOT_MARKERS[side], color=color, markersize=6, linestyle="none")
    ax.set_xlabel("$X_W$ [m]")
    ax.set_ylabel("$Y_W$ [m]")
    ax.set_title("(b) footholds against the path")
    ax.grid(alpha=0.3)
    # the lines and markers once, then one colour per run (its base path and its feet): 4 + N
    # entries, not 2 + 3N
    handles = [
        Line2D([], [], color="k", linestyle="--", linewidth=1.2, label="path $G_d$ ($Y_W$ = 0)"),
        Line2D([], [], color="0.5", linestyle=":", linewidth=1.0, label="nominal foot lines"),
        *(Line2D([], [], color="0.3", marker=_FOOT_MARKERS[side], markersize=6, linestyle="none", label=f"{side} foot") for side in ("left", "right")),
        *(Line2D([], [], color=f"C{i}", linewidth=1.5, label=run.label) for i, run in enumerate(runs)),
    ]
    _legend_below(figure, handles)
    if title:
        figure.suptitle(title)
    return _save(figure, plt, stem, formats)


def plot_tracking(
    path: str | Path,
    times_s: np.ndarray,
    x_desired_m: np.ndarray,
    runs: list[tuple[str, np.ndarray, np.ndarray, list[Foothold]]],
    title: str = "",
) -> Path:
    """Write a two-panel PNG like the paper's Fig. 2.

    Args:
        path: Output PNG.
        times_s: Time axis [s].
        x_desired_m: x_d(t) [m].
        runs: (label, x_b(t), y_b(t), footholds) per run to draw.
        title: Figure title.

    Returns:
        The written path.
    """
    plt = _pyplot()
    path = Path(path)
    figure, (ax_time, ax_path) = plt.subplots(2, 1, figsize=(8, 7.5), constrained_layout=True)
    ax_time.plot(times_s, x_desired_m, "k--", linewidth=1.5, label="$x_d(t)$")
    for label, x_base, _, _ in runs:
        ax_time.plot(times_s, x_base, linewidth=1.2, label=f"$x_b(t)$ {label}")
    ax_time.set_xlabel("t [s]")
    ax_time.set_ylabel("position along $X_W$ [m]")
    ax_time.set_title("(a) global-position tracking of $x_d(t)$")
    ax_time.grid(alpha=0.3)
    ax_time.legend(loc="upper left")

    ax_path.axhline(0.0, color="k", linestyle="--", linewidth=1.2, label="path $G_d$ ($Y_W$ = 0)")
    for i, (label, x_base, y_base, footholds) in enumerate(runs):
        color = f"C{i}"
        ax_path.plot(x_base, y_base, color=color, linewidth=0.8, alpha=0.6, label=f"base {label}")
        for side in ("left", "right"):
            feet = [f for f in footholds if f.side == side]
            if feet:
                ax_path.plot(
                    [f.x_m for f in feet], [f.y_m for f in feet], _FOOT_MARKERS[side], color=color, markersize=5, linestyle="none", label=f"{side} foot {label}"
                )
    ax_path.set_xlabel("$X_W$ [m]")
    ax_path.set_ylabel("$Y_W$ [m]")
    ax_path.set_title("(b) support-foot placements against the path")
    ax_path.grid(alpha=0.3)
    ax_path.legend(loc="upper left", fontsize=8, ncol=2)
    if title:
        figure.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def plot_rerun_targets(
    stem: str | Path,
    times_s: np.ndarray,
    logged_rad: np.ndarray,
    rerun_rad: np.ndarray,
    joint_names: Sequence[str],
    shown: Sequence[str],
    rerun_label: str,
    title: str = "",
    formats: Sequence[str] = FIGURE_FORMATS,
) -> list[Path]:
    """A re-run's joint targets beside the logged ones, one panel per joint in ``shown``, and
    their difference below each.

    Args:
        stem: Output path without its suffix.
        times_s: Tick times [s].
        logged_rad, rerun_rad: Targets per tick (ticks x joints) [rad], ``joint_names`` order.
        joint_names: The columns' joints.
        shown: The joints drawn.
        rerun_label: The re-run's legend label (e.g. "counterfactual: gains.yaml").
        title: Figure title.
        formats: File formats.
    """
    plt = _pyplot()
    figure, axes = plt.subplots(
        2, len(shown), figsize=(3.6 * len(shown), 5.5), sharex=True, constrained_layout=True, gridspec_kw={"height_ratios": [3, 2]}, squeeze=False
    )
    for column, name in enumerate(shown):
        j = list(joint_names).index(name)
        ax, ax_diff = axes[0][column], axes[1][column]
        ax.plot(times_s, np.degrees(logged_rad[:, j]), color="k", linewidth=1.2, label="logged (the trial)")
        ax.plot(times_s, np.degrees(rerun_rad[:, j]), "--", color="C3", linewidth=1.2, label=rerun_label)
        ax.set_title(name)
        ax.grid(alpha=0.3)
        ax_diff.plot(times_s, np.degrees(rerun_rad[:, j] - logged_rad[:, j]), color="C3", linewidth=1.0)
        ax_diff.set_xlabel("t [s]")
        ax_diff.grid(alpha=0.3)
    axes[0][0].set_ylabel("target $q_d$ [deg]")
    axes[1][0].set_ylabel("re-run - logged [deg]")
    axes[0][0].legend(loc="best", fontsize=8)
    if title:
        figure.suptitle(title)
    return _save(figure, plt, stem, formats)
