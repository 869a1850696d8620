"""The terminal progress reporter: one self-redrawing line per stage on a terminal, at most one plain
line per 10 % step when piped."""

from __future__ import annotations

import io

import pytest

from app.commands import progress
from app.commands.progress import TerminalProgress, format_seconds


class FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture(autouse=True)
def _width(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    monkeypatch.setenv("LINES", "24")


def test_piped_prints_one_line_per_ten_percent_step_and_the_final_line():
    out = io.StringIO()
    bar = TerminalProgress(out)
    assert not bar.tty
    for i in range(1001):
        bar.report("topology", i / 1000, f"frame {i} of 1000")
    bar.done("topology", 83.4)
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[0] == "topology:   0% frame 0 of 1000"
    assert lines[1] == "topology:  10% frame 100 of 1000"
    assert [int(line.split()[1].rstrip("%")) for line in lines[:-1]] == list(range(0, 101, 10))
    assert lines[-1] == "topology: done in 1 min 23 s"


def test_piped_skips_steps_it_never_saw_and_repeats_none():
    out = io.StringIO()
    bar = TerminalProgress(out)
    for f in (0.05, 0.07, 0.34, 0.31, 0.35, 0.99):
        bar.report("tracking", f)
    bar.report("local3d", 0.5, "track 2")
    bar.done("tracking", 2.0)
    # A line shows the percent it was given; the step only decides whether it is printed.
    assert out.getvalue().splitlines() == ["tracking:   5%", "tracking:  34%", "tracking:  99%",
                                           "local3d:  50% track 2", "tracking: done in 2.0 s"]


def test_a_stage_run_again_reports_from_the_start():
    out = io.StringIO()
    bar = TerminalProgress(out)
    bar.report("identity", 0.5)
    bar.done("identity", 1.0)
    bar.report("identity", 0.5)
    assert out.getvalue().splitlines()[-1] == "identity:  50%"


def test_tty_redraws_one_line_per_stage(monkeypatch):
    monkeypatch.setattr(progress, "REDRAW_INTERVAL_S", 0.0)
    monkeypatch.setenv("COLUMNS", "120")
    out = FakeTty()
    bar = TerminalProgress(out)
    assert bar.tty
    bar.report("topology", 0.0, "decoding")
    bar.report("topology", 0.5, "frame 500 of 1000")
    bar.done("topology", 12.25)
    bar.report("tracking", 0.25, "prompt 1 of 4")
    bar.done("tracking", 3)
    text = out.getvalue()
    lines = text.split("\n")
    assert len(lines) == 3 and lines[-1] == ""  # one finished line per stage
    draws = lines[0].split("\r")[1:]
    assert len(draws) == 3
    assert draws[1].startswith("topology     [############............]  50% frame 500 of 1000")
    assert draws[2].startswith("topology     [########################] done in 12.2 s")
    assert lines[1].split("\r")[-1].startswith("tracking     [########################] done in 3.0 s")
    # What a redraw leaves on screen: the last draw covers everything the longer earlier one wrote.
    assert len(draws[2]) >= len(draws[1].rstrip())


def test_tty_lines_fit_the_terminal_width(monkeypatch):
    monkeypatch.setattr(progress, "REDRAW_INTERVAL_S", 0.0)
    out = FakeTty()
    bar = TerminalProgress(out)
    bar.report("local3d", 0.42, "track 12: reconstructing 240 frames with a rather long explanation\nsecond line")
    drawn = out.getvalue().split("\r")[-1]
    assert len(drawn) == 79 and "\n" not in drawn
    assert drawn == "local3d      [##########..............]  42% track 12: reconstructing 240 frame"


def test_a_narrow_tty_gets_a_shorter_bar_and_keeps_the_time(monkeypatch):
    monkeypatch.setenv("COLUMNS", "50")
    out = FakeTty()
    TerminalProgress(out).done("tracking", 5)
    assert out.getvalue() == "\rtracking     [##############] done in 5.0 s\n"


def test_tty_throttles_redraws_within_one_percent():
    out = FakeTty()
    bar = TerminalProgress(out)
    for i in range(100_000):
        bar.report("topology", i / 100_000, f"frame {i}")
    # At most one redraw per whole percent in a fast loop (plus time-driven ones if the machine is slow).
    assert out.getvalue().count("\r") < 100 + 20


def test_tty_a_stage_interrupted_by_another_keeps_its_line_and_close_ends_the_last():
    out = FakeTty()
    with TerminalProgress(out) as bar:
        bar.report("tracking", 0.3)
        bar.report("local3d", 0.1)
    text = out.getvalue()
    assert text.count("\n") == 2 and text.endswith("\n")
    assert "tracking" in text.split("\n")[0] and "local3d" in text.split("\n")[1]


def test_fractions_outside_zero_to_one_are_clamped():
    out = io.StringIO()
    bar = TerminalProgress(out)
    bar.report("ingest", float("nan"))
    bar.report("ingest", 1.7)
    bar.report("ingest", -3)
    assert out.getvalue().splitlines() == ["ingest:   0%", "ingest: 100%"]


@pytest.mark.parametrize(("seconds", "text"), [(0.04, "0.0 s"), (59.94, "59.9 s"), (61, "1 min 01 s"),
                                               (4.3 * 3600, "4 h 18 min")])
def test_format_seconds(seconds, text):
    assert format_seconds(seconds) == text
