"""One progress line on stderr for long runs (simulations, sweeps, reproductions)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

#: What a progress line shows before the first part of a run: compiling it (skipped for a
#: configuration compiled before in this process, or kept with `jaxhoist.compilation.use_cache`).
COMPILING = "starting (compiling on first use)"


class Progress:
    """A single, rewritten progress line: label, percentage, elapsed time and an estimate.

    Use as a context manager; ``update`` with the amount done so far. Disabled instances
    (``enabled=False``) print nothing.

    The estimate of the time left comes from the rate since the first update: the first part
    of a run includes compiling its program (seconds, against milliseconds for each later part),
    so the first update shows none, and the time before it never enters the rate.

    Args:
        label: What is progressing, e.g. ``"simulating"``.
        total: The amount at completion (steps, designs, ...); > 0.
        enabled: Print at all.
        stream: Where to print (default ``sys.stderr``).
    """

    def __init__(self, label: str, total: float, enabled: bool = True, stream: TextIO | None = None):
        self.label = label
        self.total = max(float(total), 1e-300)
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.start = time.perf_counter()
        self.printed = False
        self.first: tuple[float, float] | None = None  # (time [s], amount) of the first update
        self.width = 0  # length of the line on screen (a shorter one is padded over it)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def phase(self, text: str) -> None:
        """Show ``text`` (e.g. ``"compiling"``) until the next update: a long step that reports
        nothing of its own."""
        if self.enabled:
            self._write(f"{self.label}: {text}  elapsed {time.perf_counter() - self.start:6.1f} s")

    def update(self, done: float, note: str = "") -> None:
        """Report ``done`` (of ``total``) and an optional ``note`` (e.g. the simulated time)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        frac = min(max(done / self.total, 0.0), 1.0)
        eta = ""
        if self.first is None:
            self.first = (now, done)
        elif 0 < frac < 1 and done > self.first[1]:
            rate = (done - self.first[1]) / max(now - self.first[0], 1e-9)  # amount per second
            eta = f"  eta {(self.total - done) / rate:6.1f} s"
        self._write(
            f"{self.label}: {100 * frac:5.1f}%{'  ' + note if note else ''}  elapsed {now - self.start:6.1f} s{eta}"
        )

    def _write(self, text: str) -> None:
        self.stream.write("\r" + text.ljust(self.width))
        self.stream.flush()
        self.width = max(self.width, len(text))
        self.printed = True

    def close(self) -> None:
        """End the line (once)."""
        if self.enabled and self.printed:
            self.stream.write("\n")
            self.stream.flush()
            self.printed = False
