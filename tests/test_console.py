"""The console helper: the status line (rewritten on a terminal, plain lines elsewhere) and the progress bar."""

import io
import re

from fogcompass import console


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_status_line_plain_stream_writes_one_line_per_update():
    out = io.StringIO()
    line = console.StatusLine(out)
    assert not line.tty
    line.update("recording a: 1 frames")
    line.update("recording a: 22 frames")
    line.done()
    assert out.getvalue() == "recording a: 1 frames\nrecording a: 22 frames\n"


def test_status_line_terminal_rewrites_in_place_and_blanks_the_rest():
    out = _Terminal()
    line = console.StatusLine(out)
    assert line.tty
    line.update("abcdef")
    line.update("xyz")
    line.done()
    line.done()  # idempotent
    assert out.getvalue() == "\rabcdef\rxyz   \n"
    console.StatusLine(out).done()  # nothing shown: no line end either
    assert out.getvalue().endswith("   \n")


def test_progress_bar_throttles_and_always_shows_the_total(monkeypatch):
    clock = iter([100.0, 100.05, 100.1, 100.15, 107.0, 107.1])
    monkeypatch.setattr(console.time, "monotonic", lambda: next(clock))
    out = io.StringIO()
    bar = console.Progress("runs", 5, stream=out)  # t0 = 100 s
    for _ in range(5):
        bar.update()  # +0.05 s (the first, shown), +0.1, +0.15 (held back: < 5 s later), +7 (shown), +7.1 (the total)
    assert bar.done == 5
    assert out.getvalue().splitlines() == [
        "runs [######------------------------] 1/5   0.0 s",
        "runs [########################------] 4/5   7.0 s",
        "runs [##############################] 5/5   7.1 s",
    ]


def test_progress_bar_on_a_terminal_ends_its_line_at_the_total():
    out = _Terminal()
    bar = console.Progress("heading Monte Carlo", 2, stream=out)
    bar.update()
    bar.update()
    text = out.getvalue()
    assert re.fullmatch(r"\rheading Monte Carlo \[#{15}-{15}\] 1/2 +\d+\.\d s"
                        r"\rheading Monte Carlo \[#{30}\] 2/2 +\d+\.\d s\n", text), repr(text)


def test_the_scenario_runner_uses_the_console_bar():
    from fogcompass.scenarios import runner

    assert runner.Progress is console.Progress
