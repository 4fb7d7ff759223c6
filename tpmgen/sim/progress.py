"""Progress on stderr for long runs (stdout stays clean for --json)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on a TTY, a line every 10 % otherwise; silent if disabled."""

    def __init__(self, label: str, total: float, enabled: bool = True, stream=None, unit: str = ""):
        self.label, self.total, self.unit = label, float(total), unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and self.total > 0
        self.tty = self.enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self._last_decile = -1
        self._last_draw = 0.0

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        frac = min(max(done / self.total, 0.0), 1.0)
        now = time.perf_counter()
        if self.tty:
            if now - self._last_draw < 0.1 and frac < 1.0:
                return
            self._last_draw = now
            width = 30
            bar = "#" * int(frac * width) + "." * (width - int(frac * width))
            self.stream.write(f"\r{self.label} [{bar}] {frac * 100:5.1f}% "
                              f"({done:.4g}/{self.total:.4g}{self.unit}, {now - self.start:.1f} s)")
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(f"{self.label}: {frac * 100:.0f}% ({done:.4g}/{self.total:.4g}{self.unit}, "
                                  f"{now - self.start:.1f} s)\n")
                self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
