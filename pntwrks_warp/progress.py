"""A plain progress bar on stderr: steps/s, simulated time, ETA (no dependency)."""

from __future__ import annotations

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
    """Progress over ``total`` steps, redrawn at most every ``interval`` seconds.

    On a terminal the line is redrawn in place; otherwise (logs, CI) a line is printed at most
    every ``log_interval`` seconds.
    """

    def __init__(self, total: int, t_end: float, *, enabled: bool = True, stream=None, width: int = 24,
                 interval: float = 0.2, log_interval: float = 10.0):
        self.total = max(int(total), 1)
        self.t_end = t_end
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.width = width
        self.interval = interval if self.tty else log_interval
        self.start = time.perf_counter()
        self._last = -1e9
        self.step = 0

    def line(self, step: int, t: float, extra: str = "") -> str:
        elapsed = time.perf_counter() - self.start
        rate = step / elapsed if elapsed > 0 else 0.0
        eta = (self.total - step) / rate if rate > 0 else float("inf")
        frac = min(step / self.total, 1.0)
        fill = int(frac * self.width)
        bar = "#" * fill + "-" * (self.width - fill)
        return (f"[{bar}] {100 * frac:5.1f}% step {step}/{self.total} t={t:.4g}/{self.t_end:.4g} s "
                f"{rate:.1f} steps/s elapsed {_fmt_duration(elapsed)} ETA {_fmt_duration(eta)}{extra}")

    def update(self, step: int, t: float, extra: str = "", force: bool = False) -> None:
        self.step = step
        if not self.enabled:
            return
        now = time.perf_counter()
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
