"""A minimal progress bar on stderr (no dependency): done/total, rate and ETA."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "frames") as bar: bar.advance(n)``.

    Redraws in place on a terminal; elsewhere (CI logs) prints at most every 10 %. The
    rate (and so the ETA) is measured from the first ``advance`` on, so a slow first
    step (compilation) does not make the rest look slow.
    Disabled entirely with ``enabled=False``.
    """

    def __init__(self, total: int, unit: str, label: str = "", enabled: bool = True) -> None:
        self.total = max(int(total), 1)
        self.unit = unit
        self.label = label
        self.enabled = enabled
        self.done = 0
        self.start = time.monotonic()
        self._tty = sys.stderr.isatty()
        self._last_decile = -1
        self._first: tuple[float, int] | None = None  # (time, done) at the first advance

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled and self._tty:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def advance(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        if not self.enabled:
            return
        now = time.monotonic()
        if self._first is None:
            # The first step carries start-up costs (JIT compilation); later rates leave it out.
            self._first = (now, self.done)
            elapsed, steady = now - self.start, self.done
        else:
            elapsed, steady = now - self._first[0], self.done - self._first[1]
        rate = steady / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total
        text = (
            f"{self.label} {self.done}/{self.total} {self.unit} "
            f"[{frac:4.0%}] {rate:.1f} {self.unit}/s ETA {eta:.0f}s"
        )
        if self._tty:
            bar = "#" * int(frac * 20)
            sys.stderr.write(f"\r{bar:<20} {text}")
            sys.stderr.flush()
        elif int(frac * 10) > self._last_decile:
            self._last_decile = int(frac * 10)
            sys.stderr.write(text + "\n")
            sys.stderr.flush()
