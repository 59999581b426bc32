"""A plain progress bar on stderr: steps/s, simulated time, ETA (no dependency)."""

from __future__ import annotations

import shutil
import sys
import time

__all__ = ["Progress"]


def _fmt_duration(s: float) -> str:
    if s != s or s == float("inf"):
        return "--:--"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Progress:
    """Progress over steps ``start``..``total``, redrawn at most every ``interval`` seconds.

    On a terminal the line is redrawn in place; otherwise (logs, CI) a line is printed at most
    every ``log_interval`` seconds. Lines fit ``columns`` (default: the terminal's width, at most
    80). The rate and the ETA are measured from the first update on, so the start-up before it
    (kernel compilation, the first frame) does not count, and a restarted run (``start`` > 0)
    counts only the steps it takes.
    """

    def __init__(self, total: int, t_end: float, *, enabled: bool = True, stream=None, start: int = 0,
                 interval: float = 0.2, log_interval: float = 10.0, columns: int | None = None):
        self.total = max(int(total), 1)
        self.t_end = t_end
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.columns = columns or min(80, shutil.get_terminal_size((80, 24)).columns)
        self.interval = interval if self.tty else log_interval
        self.start = time.perf_counter()
        self._first = None  # (step, time) of the first update: the rate is measured from there
        self._last = -1e9
        self.step = int(start)

    def line(self, step: int, t: float, extra: str = "") -> str:
        now = time.perf_counter()
        rate = None
        if self._first is not None and step > self._first[0] and now > self._first[1]:
            rate = (step - self._first[0]) / (now - self._first[1])
        eta = (self.total - step) / rate if rate else float("nan")
        frac = min(step / self.total, 1.0)
        speed = "--" if rate is None else (f"{rate:.0f}" if rate >= 100 else f"{rate:.3g}")
        sim_t = f" t={t:.3g}/{self.t_end:.3g} s"
        text = (f" {100 * frac:5.1f}% {step}/{self.total}{sim_t} {speed} steps/s "
                f"{_fmt_duration(now - self.start)} ETA {_fmt_duration(eta)}{extra}")
        room = self.columns - 1  # the last column stays free: no wrap
        if len(text) > room:  # the simulated time goes first
            text = text.replace(sim_t, "", 1)
        width = min(room - len(text) - 2, 24)
        fill = int(frac * width) if width >= 5 else 0
        return ((f"[{'#' * fill}{'-' * (width - fill)}]" if width >= 5 else "") + text)[:room]

    def update(self, step: int, t: float, extra: str = "", force: bool = False) -> None:
        self.step = step
        now = time.perf_counter()
        if self._first is None:
            self._first = (step, now)
        if not self.enabled:
            return
        if not force and now - self._last < self.interval:
            return
        self._last = now
        text = self.line(step, t, extra)
        if self.tty:
            self.stream.write("\r" + text + "\033[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self, t: float, extra: str = "") -> None:
        self.update(self.step, t, extra, force=True)
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
