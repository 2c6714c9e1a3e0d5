"""What reverse mode stores of a run: the checkpoint segments of the scan over records.

`jaxhoist.driver` scans the records in segments and `jax.checkpoint`s each record (and each
segment, when there are several). On the way back reverse mode recomputes each record's steps
from its stored state: once when every record's state is stored (one segment of all records),
twice when only the segments' states are (nested segments of ~sqrt(records) records, for any
record count). `SolverConfig.checkpoint` chooses; forward runs compute the same values either
way (to round-off).
"""

from __future__ import annotations

import math

import jax


def segment_plan(n: int) -> tuple[int, int]:
    """Checkpoint segments for ``n`` records: ``(length, segments)``.

    ``length = ceil(sqrt(n))`` records per segment and ``ceil(n / length)`` segments, the last
    one padded with skipped records (fewer than ``length``): reverse-mode memory ~ 2 sqrt(n)
    states for any ``n`` (O(1) plan), and one compiled copy of the segment (a shorter last
    segment would be a second copy of the whole step program, and of its compile time).
    """
    seg = max(1, math.isqrt(n - 1) + 1) if n > 1 else 1
    return seg, -(-n // seg)


#: Reverse mode stores the state at every record (`SolverConfig.checkpoint` "auto") while one
#: design's states take at most this many bytes [B]: a full descent (11 200 records of 1.6 kB at
#: n = 5: 18 MB, of which XLA keeps 14 MB) then recomputes each record once instead of twice.
RECORD_CHECKPOINT_BYTES = 32 * 2**20


def checkpoint_plan(mode: str, n: int, state_bytes: int, batched: bool) -> tuple[int, int]:
    """Checkpoint segments ``(length, segments)`` for ``n`` records under `SolverConfig.checkpoint`.

    "records": one segment of all ``n`` (no checkpoint of its own: reverse mode stores the
    state at each record); "segments": `segment_plan`; "auto": "records" when ``n`` states of
    ``state_bytes`` fit in `RECORD_CHECKPOINT_BYTES` and the run is not ``batched`` (one design
    of a sweep, or one chunk of a run), "segments" otherwise.
    """
    if mode == "auto":
        mode = "records" if not batched and n * state_bytes <= RECORD_CHECKPOINT_BYTES else "segments"
    return (n, 1) if mode == "records" else segment_plan(n)


def tree_bytes(tree) -> int:
    """Bytes of the arrays of ``tree`` (their shapes: per design under ``vmap``) [B]."""
    return sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(tree))
