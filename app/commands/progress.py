"""Progress of long command-line work (`lesionmap analyze`): a bar that redraws itself on a terminal,
plain lines when the output is piped into a file or a CI log.

On a terminal each stage has one line: `\\r` redraws it in place (stage, bar, percent, message cut to
the terminal's width, so the line never wraps and `\\r` keeps working), and the stage's end leaves it
finished with its time. Piped, redrawing would fill a log with thousands of lines, so a stage prints
at most one line per whole 10 % step, and always its final line."""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from typing import TextIO

BAR_CELLS = 24
STAGE_WIDTH = 12
# A terminal redraw at most this often (s) unless the whole percent changed: a stage reporting every
# frame of a 45,000-frame video must not spend its time writing to the terminal.
REDRAW_INTERVAL_S = 0.1
PIPED_STEP = 10  # percent


def _fraction(value: float) -> float:
    return 0.0 if value is None or math.isnan(value) else min(1.0, max(0.0, float(value)))


def format_seconds(seconds: float) -> str:
    seconds = max(0.0, float(seconds))
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min" if hours else f"{minutes} min {secs:02d} s"


class TerminalProgress:
    """`report(stage, fraction, message)` while a stage runs, `done(stage, seconds)` when it ends;
    `close()` (or leaving a `with` block) ends a line a failed stage left open."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self._open: str | None = None  # the stage whose terminal line is drawn but not ended
        self._drawn = ""
        self._drawn_at = -math.inf
        self._drawn_percent = -1
        self._piped_step: dict[str, int] = {}

    def __enter__(self) -> TerminalProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def report(self, stage: str, fraction: float, message: str = "") -> None:
        fraction = _fraction(fraction)
        percent = int(fraction * 100)  # floored: 100 % only when the stage really is through
        if self.tty:
            now = time.monotonic()
            if stage == self._open and percent == self._drawn_percent and now - self._drawn_at < REDRAW_INTERVAL_S:
                return
            self._draw(stage, self._line(stage, fraction, f"{percent:3d}%", message), percent, now)
            return
        step = percent // PIPED_STEP
        if step <= self._piped_step.get(stage, -1):
            return
        self._piped_step[stage] = step
        self._write(f"{stage}: {percent:3d}%{' ' + message if message else ''}\n")

    def done(self, stage: str, seconds: float) -> None:
        if self.tty:
            self._draw(stage, self._line(stage, 1.0, "done", f"in {format_seconds(seconds)}"), 100, time.monotonic())
            self._write("\n")
            self._open, self._drawn = None, ""
        else:
            self._write(f"{stage}: done in {format_seconds(seconds)}\n")
        self._piped_step.pop(stage, None)

    def close(self) -> None:
        if self._open is not None:
            self._write("\n")
            self._open, self._drawn = None, ""

    def _line(self, stage: str, fraction: float, amount: str, message: str) -> str:
        width = self._columns() - 1  # a line that fills the last column wraps on some terminals
        # A narrow terminal gets a shorter bar, so that the percent and some message still show.
        cells = max(8, min(BAR_CELLS, width - STAGE_WIDTH - 3 - len(amount) - 16))
        filled = int(round(fraction * cells))
        line = f"{stage:<{STAGE_WIDTH}} [{'#' * filled}{'.' * (cells - filled)}] {amount}"
        if message:
            line += f" {' '.join(message.split())}"  # one line: a newline in a message would break \r
        return line[:max(10, width)]

    def _draw(self, stage: str, line: str, percent: int, now: float) -> None:
        if self._open is not None and self._open != stage:
            self._write("\n")  # another stage's line stays as it was last drawn
            self._drawn = ""
        # Spaces over what is left of a longer earlier line (no terminal escape codes needed).
        self._write("\r" + line + " " * max(0, len(self._drawn) - len(line)))
        self._open, self._drawn, self._drawn_at, self._drawn_percent = stage, line, now, percent

    def _columns(self) -> int:
        try:
            return os.get_terminal_size(self.stream.fileno()).columns
        except (AttributeError, OSError, ValueError):
            return shutil.get_terminal_size((80, 24)).columns

    def _write(self, text: str) -> None:
        self.stream.write(text)
        self.stream.flush()
