"""The loop's progress bar on stderr."""
from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on stderr, shown once a run passes two seconds."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled = total, enabled
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.shown = False

    def update(self, k: int):
        now = time.perf_counter()
        if not self.enabled or now - self.t0 < 2.0 or now - self.last < 0.2:
            return
        self.last, self.shown = now, True
        frac = (k + 1) / self.total
        bar = "#" * int(30 * frac)
        eta = (now - self.t0) * (1 - frac) / max(frac, 1e-9)
        sys.stderr.write(f"\r  [{bar:<30s}] {100 * frac:5.1f}%  {eta:5.1f} s left")
        sys.stderr.flush()

    def close(self):
        if self.shown:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()
