"""Progress on the console: one status line on stderr, shared by the command line and the scenario runner.

:class:`StatusLine` is a line a long run keeps up to date: on a terminal it is rewritten in place
(``\\r``), anywhere else (a log file, a pipe, a test's captured stderr) every update is a line of its own.
:class:`Progress` counts finished tasks and shows them on a :class:`StatusLine` as a bar, at most every
0.2 s on a terminal and every 5 s elsewhere, and always at the end.

>>> line = StatusLine()                                       # doctest: +SKIP
>>> line.update("recording run.fcrec:  1.0 s  1000 frames")   # doctest: +SKIP
>>> line.done()                                               # doctest: +SKIP
>>> bar = Progress("runs", 16)                                # doctest: +SKIP
>>> bar.update()                                              # doctest: +SKIP
"""

from __future__ import annotations

import sys
import time

__all__ = ["StatusLine", "Progress"]

#: least time between two redraws of a :class:`Progress` bar [s]: on a terminal, elsewhere
_REDRAW_TTY_S = 0.2
_REDRAW_PLAIN_S = 5.0
#: characters of a :class:`Progress` bar
_BAR_WIDTH = 30


class StatusLine:
    """A status line on ``stream`` (default ``sys.stderr``): rewritten on a terminal, one line per update otherwise.

    Attributes
    ----------
    tty : bool
        The stream is a terminal (updates rewrite the line).
    """

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._width = 0

    def update(self, text: str) -> None:
        """Show ``text`` (on a terminal in place of the previous text, blanking what is left of it)."""
        if self.tty:
            pad = max(0, self._width - len(text))
            self.stream.write("\r" + text + " " * pad)
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def done(self) -> None:
        """End the line (on a terminal: a line end after the last text; idempotent)."""
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0


class Progress:
    """A progress bar ``LABEL [####------] DONE/TOTAL  T s`` of ``total`` tasks on a :class:`StatusLine`.

    Parameters
    ----------
    label : str
        What is counted, shown before the bar.
    total : int
        Tasks in all (at least 1 is assumed).
    stream : file, optional
        Where the bar goes (default ``sys.stderr``).

    Attributes
    ----------
    done : int
        Tasks finished so far.
    """

    def __init__(self, label: str, total: int, stream=None):
        self.label, self.total = label, max(1, int(total))
        self.line = StatusLine(stream)
        self.done = 0
        self._last = 0.0
        self._t0 = time.monotonic()

    def update(self, n: int = 1) -> None:
        """Count ``n`` more finished tasks; redraw the bar if it is due (always at the total)."""
        self.done += n
        now = time.monotonic()
        if self.done < self.total and now - self._last < (_REDRAW_TTY_S if self.line.tty else _REDRAW_PLAIN_S):
            return
        self._last = now
        filled = int(_BAR_WIDTH * (self.done / self.total))
        bar = "#" * filled + "-" * (_BAR_WIDTH - filled)
        self.line.update(f"{self.label} [{bar}] {self.done}/{self.total} {now - self._t0:5.1f} s")
        if self.done >= self.total:
            self.line.done()
