"""Batch progress: a one-line bar with counts, rate and ETA on a terminal, plain lines otherwise."""
from __future__ import annotations

import sys
import time
from typing import TextIO


def _dur(s: float) -> str:
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class Progress:
    """``total`` tasks to run this time (inputs skipped on resume are not counted)."""

    def __init__(self, total: int, stream: TextIO | None = None, tty: bool | None = None,
                 width: int = 24) -> None:
        self.total, self.stream, self.width = total, stream or sys.stderr, width
        self.tty = self.stream.isatty() if tty is None else tty
        self.t0 = time.monotonic()
        self.counts = {"ok": 0, "error": 0, "timeout": 0}
        self._last = 0.0

    @property
    def done(self) -> int:
        return sum(self.counts.values())

    def rate_per_min(self) -> float:
        dt = time.monotonic() - self.t0
        return 60.0 * self.done / dt if dt > 0 else 0.0

    def _tail(self) -> str:
        rate = self.rate_per_min()
        left = self.total - self.done
        eta = _dur(60.0 * left / rate) if rate > 0 and left else ("0s" if not left else "?")
        c = self.counts
        return (f"{self.done}/{self.total} (ok {c['ok']}, error {c['error']}, timeout "
                f"{c['timeout']}) | {rate:.1f}/min | ETA {eta}")

    def finished(self, name: str, status: str, seconds: float | None) -> None:
        self.counts[status] = self.counts.get(status, 0) + 1
        if self.tty:
            self.tick(force=True)
        else:
            took = f" in {seconds:.1f} s" if seconds is not None else ""
            print(f"batch: {name}: {status}{took} | {self._tail()}", file=self.stream, flush=True)

    def tick(self, force: bool = False) -> None:
        """Redraw the bar (terminal only), at most twice a second."""
        now = time.monotonic()
        if not self.tty or (not force and now - self._last < 0.5):
            return
        self._last = now
        filled = int(self.width * self.done / self.total) if self.total else self.width
        bar = "#" * filled + "." * (self.width - filled)
        print(f"\r[{bar}] {self._tail()} ", end="", file=self.stream, flush=True)

    def close(self) -> None:
        if self.tty:
            self.tick(force=True)
            print(file=self.stream, flush=True)
