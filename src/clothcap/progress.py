"""Progress of a stage: a tqdm bar on a terminal, plain lines in a log (``progress_bar``).

The one progress type (``Progress``) every stage, algorithm and benchmark uses:
``progress_bar`` returns one (a tqdm bar or a ``PlainProgress``), and a function that
reports its progress takes ``progress: Progress | None`` and calls, on it,

- ``update(n)`` as ``n`` more units get done;
- ``reset(total)`` first, when it knows how many units there are (the caller may know
  instead and make the bar with that ``total``);
- ``reset(total)`` then ``set_description(name)`` at the start of each phase, when it
  counts several (``"mesh: hole filling"``, then ``"mesh: smoothing"``, ...).

``start_phase`` and ``advance`` do the last two, and nothing when ``progress`` is None.
"""

from __future__ import annotations

import sys
import time
from typing import Protocol

from tqdm import tqdm

#: Progress in a log (stderr not a terminal): a line every PROGRESS_SECONDS at most apart,
#: at every PROGRESS_STEP of the total and at the end.
PROGRESS_SECONDS = 10.0
PROGRESS_STEP = 0.1


class Progress(Protocol):
    """The one progress type: what ``progress_bar`` returns (tqdm or ``PlainProgress``).

    Attributes
    ----------
    n : int
        Units done.
    total : int or None
        Units to do, None if unknown.
    """

    n: int
    total: int | None

    def update(self, n: int = 1) -> object:
        """Count ``n`` more units done."""

    def reset(self, total: int | None = None) -> object:
        """Count again from 0 (a new phase), of ``total`` units."""

    def set_description(self, desc: str) -> object:
        """Name what is counted from now on."""

    def close(self) -> object:
        """End the display."""


class PlainProgress:
    """A tqdm stand-in for logs: plain lines like ``acquire: 24/120 frames (20%), 0.9
    s/frame, ETA 1m26s`` on stderr (``update``, ``n``, ``reset``, ``refresh``, ``write``,
    ``close``).

    Parameters
    ----------
    total : int or None
        Units of work; None if unknown.
    desc, unit : str
        What is counted, e.g. "acquire" and "frame".
    silent : bool
        Print nothing but ``write`` (progress turned off).
    """

    def __init__(self, total: int | None, desc: str, unit: str, *, silent: bool = False):
        self.total, self.desc, self.unit, self.n = total, desc, unit, 0
        self.silent = silent
        self._start = self._last = time.monotonic()
        self._step, self._shown = 0, 0

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done."""
        self.n += n
        self.refresh()

    def refresh(self) -> None:
        """Print a line if one is due (after ``n`` was set directly)."""
        if self.silent or self.n <= self._shown:
            return
        now = time.monotonic()
        step = int(self.n / (self.total * PROGRESS_STEP)) if self.total else 0
        if step > self._step or now - self._last >= PROGRESS_SECONDS or self.n == self.total:
            self._step, self._last, self._shown = step, now, self.n
            self.write(self.line(now - self._start))

    def line(self, elapsed: float) -> str:
        """The progress line after ``elapsed`` seconds."""
        unit = self.unit if (self.total or self.n) == 1 else f"{self.unit}s"
        if self.total:
            done = f"{self.n}/{self.total} {unit} ({100 * self.n // self.total}%)"
        else:
            done = f"{self.n} {unit}"
        rate = elapsed / self.n
        text = f"{self.desc}: {done}, {rate:.{2 if rate < 1 else 1}f} s/{self.unit}"
        if self.total and self.n < self.total:
            text += f", ETA {_duration(rate * (self.total - self.n))}"
        return text

    def set_description(self, desc: str) -> None:
        """Name what is counted from now on."""
        self.desc = desc

    def reset(self, total: int | None = None) -> None:
        """Count again from 0, of ``total`` units (a new phase), as tqdm's ``reset``; the
        final count so far is printed first if not shown yet."""
        self.close()
        self.total, self.n = total, 0
        self._start = self._last = time.monotonic()
        self._step, self._shown = 0, 0

    def write(self, message: str, file=None) -> None:
        """Print ``message`` on its own line (stderr by default)."""
        print(message, file=file or sys.stderr, flush=True)

    def close(self) -> None:
        """Print the final count if not shown yet."""
        if not self.silent and self.n > self._shown:
            self._shown = self.n
            self.write(self.line(time.monotonic() - self._start))

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RecordedProgress(PlainProgress):
    """A silent ``PlainProgress`` that records every ``update``: the phase (description),
    the units done in it and the wall and CPU clocks (what the benchmarks time phases by).

    Parameters
    ----------
    desc, unit : str
        What is counted, until a phase names itself.

    Attributes
    ----------
    records : list of (str, int, float, float)
        (phase, units done, ``time.perf_counter()``, ``time.process_time()``) per update.
    """

    def __init__(self, desc: str = "", unit: str = "unit"):
        super().__init__(None, desc, unit, silent=True)
        self.records: list[tuple[str, int, float, float]] = []

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done, and record it."""
        super().update(n)
        self.records.append((self.desc, self.n, time.perf_counter(), time.process_time()))


def _duration(seconds: float) -> str:
    """``1m26s``, ``45s``, ``2h03m``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def start_phase(progress: Progress | None, total: int | None, desc: str | None = None) -> None:
    """Start counting a phase of ``total`` units on ``progress`` (nothing if it is None).

    Parameters
    ----------
    progress : Progress or None
        Where progress goes.
    total : int or None
        Units of the phase.
    desc : str, optional
        Its name (``"mesh: smoothing"``); by default the display keeps its own.
    """
    if progress is not None:
        progress.reset(total)
        if desc is not None:
            progress.set_description(desc)


def advance(progress: Progress | None, n: int = 1) -> None:
    """Count ``n`` more units done on ``progress`` (nothing if it is None).

    Parameters
    ----------
    progress : Progress or None
        Where progress goes.
    n : int
        Units done.
    """
    if progress is not None:
        progress.update(n)


def progress_bar(
    total: int | None,
    desc: str,
    unit: str,
    *,
    enabled: bool = True,
    in_logs: bool = True,
    **tqdm_options,
):
    """A progress display: a tqdm bar on a terminal, plain lines (``PlainProgress``) in a log.

    Parameters
    ----------
    total : int or None
        Units of work.
    desc, unit : str
        What is counted.
    enabled : bool
        False: show nothing.
    in_logs : bool
        False: show nothing when stderr is not a terminal (for a display that only
        summarises other ones).
    **tqdm_options
        Passed to tqdm on a terminal (e.g. ``position``).

    Returns
    -------
    Progress
        A tqdm bar, or a ``PlainProgress``.
    """
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):
        tty = False
    if enabled and tty:
        return tqdm(total=total, desc=desc, unit=unit, **tqdm_options)
    return PlainProgress(total, desc, unit, silent=not enabled or not in_logs)


__all__ = [
    "PROGRESS_SECONDS",
    "PROGRESS_STEP",
    "PlainProgress",
    "Progress",
    "RecordedProgress",
    "advance",
    "progress_bar",
    "start_phase",
]
