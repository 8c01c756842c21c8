"""Paper-style figures (Fig. 2): x_b and x_d over time, and footprints against the path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nao_lab.trial.metrics import Foothold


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
    import matplotlib

    matplotlib.use("Agg")  # files only: never needs a display
    import matplotlib.pyplot as plt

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
    markers = {"left": "^", "right": "v"}
    for i, (label, x_base, y_base, footholds) in enumerate(runs):
        color = f"C{i}"
        ax_path.plot(x_base, y_base, color=color, linewidth=0.8, alpha=0.6, label=f"base {label}")
        for side in ("left", "right"):
            feet = [f for f in footholds if f.side == side]
            if feet:
                ax_path.plot([f.x_m for f in feet], [f.y_m for f in feet], markers[side], color=color,
                             markersize=5, linestyle="none", label=f"{side} foot {label}")  # fmt: skip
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
