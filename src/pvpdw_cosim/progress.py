"""A plain progress bar on stderr for one or several long tasks at once (sweeps, continuation).

On a terminal it redraws one line; otherwise (a log file, a pipe) it prints a line at most
every `interval` seconds and when a sweep ends, so logs stay short.
"""
from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, labels: list[str], totals: list[int], stream: TextIO | None = None,
                 enabled: bool = True, interval: float = 5.0, width: int = 24) -> None:
        self.labels = labels
        self.totals = list(totals)
        self.done = [0] * len(labels)
        self.text = [""] * len(labels)
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.interval = interval
        self.width = width
        self.t0 = time.perf_counter()
        self._last = -float("inf")

    def update(self, idx: int, done: int, text: str = "") -> None:
        self.done[idx] = done
        self.text[idx] = text
        self._draw()

    def update_fraction(self, idx: int, fraction: float, text: str = "") -> None:
        """Task `idx` is `fraction` (0..1) done: for tasks measured by a parameter range."""
        self.update(idx, int(round(min(max(fraction, 0.0), 1.0) * self.totals[idx])), text)

    def finish(self, idx: int, text: str = "") -> None:
        """Task `idx` ended (perhaps early, at a fall): its total becomes what it did."""
        self.totals[idx] = self.done[idx]
        self.text[idx] = text
        self._draw(force=True)

    def _line(self) -> str:
        total, done = sum(self.totals), sum(self.done)
        frac = done / total if total else 1.0
        fill = int(round(frac * self.width))
        parts = " | ".join(f"{lab}: {t}" if t else lab for lab, t in zip(self.labels, self.text))
        return (f"[{'#' * fill}{'.' * (self.width - fill)}] {done}/{total} "
                f"{time.perf_counter() - self.t0:6.1f} s  {parts}")

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            self.stream.write("\r\033[K" + self._line()[:200])
            self.stream.flush()
        elif force or now - self._last >= self.interval:
            self.stream.write(self._line() + "\n")
            self.stream.flush()
            self._last = now

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
