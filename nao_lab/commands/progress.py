"""A progress bar on stderr for long commands (hidden when stderr is not a terminal)."""

from __future__ import annotations

import sys
from collections.abc import Callable

from tqdm import tqdm


class ProgressBar:
    """A context manager giving a ``fraction -> None`` callback.

    Args:
        description: Label in front of the bar.
        enabled: Show the bar; by default only on an interactive stderr.
    """

    def __init__(self, description: str, enabled: bool | None = None):
        self.description = description
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._bar: tqdm | None = None

    def __enter__(self) -> Callable[[float], None]:
        self._bar = tqdm(
            total=100,
            desc=self.description,
            unit="%",
            disable=not self.enabled,
            file=sys.stderr,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}",
        )

        def update(fraction: float) -> None:
            target = int(round(100 * min(max(fraction, 0.0), 1.0)))
            self._bar.update(target - self._bar.n)

        return update

    def __exit__(self, *exc_info: object) -> None:
        if self._bar is not None:
            self._bar.close()
