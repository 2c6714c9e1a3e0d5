"""One progress line on stderr for long runs (simulations, sweeps, reproductions)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """A single, rewritten progress line: label, percentage, elapsed time and an estimate.

    Use as a context manager; ``update`` with the amount done so far. Disabled instances
    (``enabled=False``) print nothing.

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

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, done: float, note: str = "") -> None:
        """Report ``done`` (of ``total``) and an optional ``note`` (e.g. the simulated time)."""
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        frac = min(max(done / self.total, 0.0), 1.0)
        eta = f"  eta {elapsed * (1 - frac) / frac:6.1f} s" if 0 < frac < 1 else ""
        text = f"\r{self.label}: {100 * frac:5.1f}%{'  ' + note if note else ''}  elapsed {elapsed:6.1f} s{eta}"
        self.stream.write(text)
        self.stream.flush()
        self.printed = True

    def close(self) -> None:
        """End the line (once)."""
        if self.enabled and self.printed:
            self.stream.write("\n")
            self.stream.flush()
            self.printed = False
