"""Progress of long command-line work on a terminal, and silence everywhere else.

``bipgait solve`` (one solve or ``--multistart``) and ``bipgait atlas`` feed a
:class:`TerminalProgress`: one status line, redrawn in place (carriage return, erase to
the end of the line) at most :data:`REDRAW_S` apart, with the solver's iteration, cost
J, constraint violation, the speeds or starts done and still to do, and the elapsed
time. Messages (e.g. an atlas speed's outcome) are printed above it. Where the stream
is not a terminal (logs, CI, a pipe) the status line is never written, only the
messages, as plain lines: the line exists only for a person watching.
"""
from __future__ import annotations

import sys
import time

REDRAW_S = 0.1
"""Least time between two redraws of the status line (s)."""


class TerminalProgress:
    """One status line on ``stream`` (default stderr), drawn only if it is a TTY."""

    def __init__(self, stream=None, *, enabled: bool | None = None, clock=time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.clock = clock
        self.started = clock()
        self.task = ""
        self.done = 0
        self.total = 0
        self.unit = ""
        self.detail = ""
        self._drawn = False
        self._last_draw = -1e9

    # -- what is going on -----------------------------------------------------------
    def set_task(self, task: str, *, done: int | None = None, total: int | None = None,
                 unit: str | None = None) -> None:
        """What is being worked on (e.g. "0.500 m/s"), and the count of units (speeds,
        starts) done out of ``total``."""
        self.task = task
        if done is not None:
            self.done = done
        if total is not None:
            self.total = total
        if unit is not None:
            self.unit = unit
        self.detail = ""
        self._draw(force=True)

    def solver(self, progress, task: str | None = None) -> None:
        """A solver iteration (``gait.solve.Progress``): iteration, cost, violation;
        ``task`` names what is solved when it changes (e.g. the atlas's next speed)."""
        if task is not None and task != self.task:
            self.task = task
        self.detail = (f"iteration {progress.iteration:4d}  J {progress.cost:.4g}  "
                       f"violation {progress.constraint_violation:.2e}")
        self._draw()

    def finished_one(self, message: str = "") -> None:
        """One unit done; ``message`` (if any) is printed above the status line."""
        self.done += 1
        self.detail = ""
        if message:
            self.message(message)
        self._draw(force=True)

    def message(self, text: str) -> None:
        """A line of output: above the status line on a terminal, plainly elsewhere."""
        if not self.enabled:
            self.stream.write(text + "\n")
            self.stream.flush()
            return
        self._clear()
        self.stream.write(text + "\n")
        self.stream.flush()
        self._draw(force=True)

    def close(self) -> None:
        """Erase the status line (the final report is printed by the caller)."""
        if self.enabled:
            self._clear()
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- drawing ------------------------------------------------------------------
    def line(self) -> str:
        parts = []
        if self.total:
            parts.append(f"[{self.done}/{self.total} {self.unit} done, "
                         f"{self.total - self.done} to do]")
        if self.task:
            parts.append(self.task)
        if self.detail:
            parts.append(self.detail)
        parts.append(f"elapsed {self.clock() - self.started:6.1f} s")
        return "  ".join(parts)

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write("\r\x1b[K")
            self._drawn = False

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = self.clock()
        if not force and now - self._last_draw < REDRAW_S:
            return
        self._last_draw = now
        self.stream.write("\r\x1b[K" + self.line())
        self.stream.flush()
        self._drawn = True
