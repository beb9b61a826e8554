"""A one-line progress bar on stderr for long continuation runs."""
from __future__ import annotations

import sys
import time


class Progress:
    """Redraws `[#####-----]  50% text` in place; a no-op when disabled."""

    def __init__(self, enabled: bool = True, width: int = 30, stream=None):
        self.enabled, self.width = enabled, width
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self._last = ""

    def update(self, fraction: float, text: str = "") -> None:
        if not self.enabled:
            return
        f = min(max(fraction, 0.0), 1.0)
        n = int(round(f * self.width))
        line = (f"[{'#' * n}{'-' * (self.width - n)}] {100 * f:3.0f}% "
                f"{time.perf_counter() - self.start:6.1f}s {text}")
        pad = max(len(self._last) - len(line), 0)
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()
        self._last = line

    def close(self) -> None:
        if self.enabled and self._last:
            self.stream.write("\n")
            self.stream.flush()
            self._last = ""
