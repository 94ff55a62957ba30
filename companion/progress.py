"""A small progress bar for long runs (stderr, redrawn in place, silent when not a TTY
unless forced), and how far a search is (:func:`search_done`), for a mission's bar.

A search's bar is not the step limit's: a mission ends when its expected targets are all
confirmed, or when nothing is left to search, mostly long before ``max_steps`` (the small
mission: 520 of 6000 steps, a bar ending at 9 %). :func:`search_done` is the largest of
the three fractions each of which reaches 1 where one of those endings comes, so the bar
ends at (or, for a search that stops with some area unsearched, near) 100 %, and never goes
back, as none of them does.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

__all__ = ["Progress", "SearchBar", "search_done"]


def search_done(step: int, max_steps: int, found: int, expected: int, coverage: float) -> float:
    """How much of a search is done, 0..1: the largest of the share of the step limit taken,
    of the ``expected`` targets confirmed (none expected: 0) and the ``coverage`` (searched
    fraction of the area)."""
    targets = found / expected if expected > 0 else 0.0
    return min(1.0, max(step / max(max_steps, 1), targets, coverage))


class Progress:
    """``with Progress(total, "trials") as bar: bar.update(1, note="...")``; with ``counts``
    False the bar says the percentage done instead of ``done/total``."""

    def __init__(self, total: int, label: str, stream: TextIO | None = None,
                 enabled: bool | None = None, width: int = 30, counts: bool = True) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.width = width
        self.counts = counts
        self.done = 0
        self.note = ""
        self._t0 = time.monotonic()
        self._last = 0.0

    def __enter__(self) -> Progress:
        self._draw(force=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self._draw(force=True)
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()

    def update(self, n: int = 1, note: str | None = None) -> None:
        self.done = min(self.done + n, self.total)
        if note is not None:
            self.note = note
        self._draw()

    def set(self, done: int, note: str | None = None) -> None:
        self.done = min(done, self.total)
        if note is not None:
            self.note = note
        self._draw()

    def set_fraction(self, fraction: float, note: str | None = None) -> None:
        """Done to ``fraction`` (0..1) of the total."""
        self.set(round(fraction * self.total), note)

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < 0.1:
            return
        self._last = now
        frac = self.done / self.total
        fill = int(frac * self.width)
        elapsed = now - self._t0
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        bar = "#" * fill + "-" * (self.width - fill)
        done = f"{self.done}/{self.total}" if self.counts else f"{frac:4.0%}"
        self.stream.write(
            f"\r{self.label} [{bar}] {done} {elapsed:5.0f}s eta {eta:4.0f}s "
            f"{self.note}"[:120].ljust(120)
        )
        self.stream.flush()


class SearchBar:
    """A search's bar: ``bar`` (a :class:`Progress` of any total, best without counts) set to
    :func:`search_done`, with the step, targets and coverage as its note. :meth:`tick` is an
    ``on_step(step, searcher)`` callback that redraws every ``every`` steps; :meth:`show` sets
    it from given figures (the mission's result at its end)."""

    def __init__(self, bar: Progress, max_steps: int, expected: int, every: int) -> None:
        self.bar, self.max_steps, self.expected, self.every = bar, max_steps, expected, every

    def show(self, step: int, found: int, coverage: float) -> None:
        self.bar.set_fraction(search_done(step, self.max_steps, found, self.expected, coverage),
                              f"step {step} found {found}/{self.expected} cov {coverage:.0%}")

    def tick(self, step: int, searcher: Any) -> None:
        if step % self.every == 0:
            self.show(step, len(searcher.found), searcher.maps.coverage)
