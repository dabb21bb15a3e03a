"""Progress of long commands on a terminal: ``label [#####-----]  512/1000 trials  3.2 s``.

One helper for every command that can run for more than a few seconds
(design stages, Monte Carlo, model comparison). It writes to stderr, and only
when stderr is a terminal: redirected or piped output, CI logs and tests stay
quiet, and stdout is never touched.
"""

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Counted work (``update(done)``) or named stages (``stage(name)``), redrawn on one line.

    Parameters
    ----------
    total : int, optional
        Amount of counted work (trials, folds...); ``None`` for stage-only progress.
    label : str
        What is running, e.g. ``"Monte Carlo"``.
    unit : str
        What ``total`` counts, e.g. ``"trials"``.
    stream : file, optional
        Default ``sys.stderr``.
    enabled : bool, optional
        Default: whether ``stream`` is a terminal.
    rate : float, [1/s]
        Most redraws per second.
    width : int
        Characters of the bar.
    """

    def __init__(self, total=None, label="", *, unit="", stream=None, enabled=None, rate=10.0, width=30):
        self.total = None if total is None else int(total)
        self.label, self.unit, self.width = label, unit, width
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.period = 1.0 / rate
        self.start = time.perf_counter()
        self._last = float("-inf")
        self._shown = 0          # length of the line on screen, to blank it when it shrinks
        self._stage = ""

    def _elapsed(self):
        return f"{time.perf_counter() - self.start:.1f} s"

    def _draw(self, text, force=False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.period:
            return
        pad = " " * max(0, self._shown - len(text))
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._shown = len(text)
        self._last = now

    def update(self, done):
        """``done`` of ``total`` units finished."""
        total = max(self.total or 0, 1)
        filled = int(self.width * min(done, total) / total)
        unit = f" {self.unit}" if self.unit else ""
        stage = f" {self._stage}" if self._stage else ""
        self._draw(f"{self.label}{stage} [{'#' * filled}{'-' * (self.width - filled)}] "
                   f"{done:>{len(str(self.total))}}/{self.total}{unit}  {self._elapsed()}",
                   force=done >= total)

    def stage(self, name):
        """A named stage starts (e.g. ``"relaxation"``); shown at once."""
        self._stage = name
        self._draw(f"{self.label}: {name} ...  {self._elapsed()}", force=True)

    def close(self):
        """End the progress line (blanks it, so the command's own output starts clean)."""
        if self.enabled and self._shown:
            self.stream.write("\r" + " " * self._shown + "\r")
            self.stream.flush()
            self._shown = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
