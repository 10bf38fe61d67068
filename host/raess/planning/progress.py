"""A progress bar over the named steps of a long run (tqdm, on stderr)."""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType
from typing import Self

from tqdm import tqdm


class Progress:
    def __init__(self, steps: Sequence[str], enabled: bool = True) -> None:
        self.steps = list(steps)
        self._bar = tqdm(total=len(self.steps), disable=not enabled, unit="step", leave=False)
        self._done = 0

    def step(self, name: str) -> None:
        """Mark the start of step ``name`` (steps before it count as done)."""
        if name in self.steps:
            done = self.steps.index(name)
            self._bar.update(max(0, done - self._done))
            self._done = max(self._done, done)
        self._bar.set_description(name)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        if et is None:
            self._bar.update(len(self.steps) - self._done)
        self.close()
