"""Documented resource limits, checked before any work: one-line ``ValueError`` naming the field.

A run is refused when it would exceed a limit below, instead of hanging in the time loop,
failing inside XLA with a multi-terabyte allocation, or raising ``MemoryError`` /
``OverflowError`` deep in NumPy. Every check works on concrete host values only (no tracing, no
compilation) and answers in milliseconds. The limits are generous for engineering use (the
paper's case uses 5 elements, 112 000 steps, one design) and exist to turn absurd input into a
clear error; the memory estimate compares a run's needs with what the machine has.

Limits:
    MAX_ROPES: ropes of one hoist (multi-rope friction hoists have 2 to 10).
    MAX_ELEMENTS: elements per rope (converged results need 5 to 80; the modal analysis forms
        dense matrices of the full model, so its cost grows with the cube of this).
    MAX_STEPS: time steps of one run (the paper's descent is 112 000 steps of 1 ms; 10^7 steps
        take minutes to an hour).
    MAX_DESIGNS: designs of one sweep, drum samples of one tolerance design, points of a
        frequency track (each design is a whole simulation).
    MAX_CONTACT_ITERATIONS: Newton iterations per step of the smooth contact law.
    MAX_ROPE_LENGTH: longest rope [m] (5 x the deepest shafts, about 4 km).
    MAX_FILE_BYTES: largest input file (case file, CSV log) read into memory.
    MEMORY_FRACTION: share of the machine's memory a run may be estimated to need.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

MAX_ROPES = 32
MAX_ELEMENTS = 1000
MAX_STEPS = 10_000_000
MAX_DESIGNS = 100_000
MAX_CONTACT_ITERATIONS = 100
MAX_ROPE_LENGTH = 20_000.0
MAX_FILE_BYTES = 64 * 2**20
MEMORY_FRACTION = 0.75

#: Copies of the recorded output alive at the peak (device result, host arrays, chunks joined).
OUTPUT_COPIES = 4
#: Safety factor on the step's working set (XLA temporaries, double buffering).
STEP_OVERHEAD = 8
#: Steps whose matrices are planned together (see jaxhoist.driver.PLAN_GROUP_MAX).
PLAN_GROUP = 50
#: Dense (D, D) matrices alive at once in the modal analysis (SVD, products, eigenvectors).
MODAL_MATRICES = 12


class LimitError(ValueError):
    """An input exceeds a documented limit of `jaxhoist.limits`."""


def _label(field: str, labels: Mapping[str, str] | None) -> str:
    """``field``, or ``"--option (field)"`` when ``labels`` maps it to a command-line option."""
    option = (labels or {}).get(field.split(".")[-1])
    return f"{option} ({field})" if option else field


def check_count(name: str, value: Any, limit: int, what: str, minimum: int = 1) -> int:
    """Refuse a count that is not an integer in ``[minimum, limit]``.

    Args:
        name: the option or field named in the message (e.g. ``"--xi"``).
        value: the count.
        limit: the largest allowed count.
        what: what is counted, plural (e.g. ``"designs"``).
        minimum: the smallest allowed count.

    Returns:
        The count as an ``int``.

    Raises:
        LimitError: above ``limit``. ValueError: not an integer, or below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r} must be an integer number of {what}")
    if value < minimum:
        raise ValueError(f"{name} = {value} must be >= {minimum} ({what})")
    if value > limit:
        raise LimitError(f"{name} = {value} {what} exceeds the limit of {limit:,} (jaxhoist.limits)")
    return int(value)


def machine_memory() -> int:
    """The memory this process may use [bytes]: physical memory, or a lower cgroup limit."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 2**40
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < total:
            total = int(text)
    return int(total)


def memory_budget() -> int:
    """The memory a run may be estimated to need [bytes]: ``MEMORY_FRACTION`` of `machine_memory`."""
    return int(MEMORY_FRACTION * machine_memory())


def dofs(n_ropes: int, n_elements: int) -> int:
    """Degrees of freedom D of the model: 2 (2 n + 1) per rope and 3 of the conveyance."""
    return n_ropes * 2 * (2 * n_elements + 1) + 3


def record_bytes(n_ropes: int) -> int:
    """Bytes of one recorded sample of `jaxhoist.Result` (9 + 6 k floats, k + 1 booleans)."""
    return 8 * (9 + 6 * n_ropes) + n_ropes + 1


def run_memory(n_ropes: int, n_elements: int, samples: int, designs: int = 1, in_flight: int | None = None) -> int:
    """Estimated peak memory of a run [bytes]: its recorded output and the compiled step's working set.

    Args:
        n_ropes: ropes k.
        n_elements: elements per rope n.
        samples: recorded samples per design (records + 1).
        designs: designs whose outputs are kept (a sweep keeps all).
        in_flight: designs simulated at once (a sweep's chunk; default ``designs``).

    Returns:
        An order-of-magnitude estimate with the safety factors ``OUTPUT_COPIES`` and ``STEP_OVERHEAD``.
    """
    k, n = n_ropes, n_elements
    d = dofs(k, n)
    in_flight = designs if in_flight is None else min(in_flight, designs)
    output = OUTPUT_COPIES * samples * designs * record_bytes(k)
    frame = 3 * 36 * k * n + 16 * 8 * k * n + (16 * k * n * n if n <= 8 else 0) + d  # matrices, factor, load
    state = 12 * d + 8 * k  # Q, V, A, A_alg, multipliers, mask, predictors
    step = 8 * STEP_OVERHEAD * (PLAN_GROUP * frame + 4 * k * d + in_flight * state)
    return int(output + step)


def modal_memory(n_ropes: int, n_elements: int, points: int = 1) -> int:
    """Estimated peak memory [bytes] of the modal analysis at ``points`` lengths at once (dense ``(D, D)``)."""
    d = dofs(n_ropes, n_elements)
    return int(8 * MODAL_MATRICES * points * d * d)


def check_memory(need: int, what: str) -> None:
    """Refuse work estimated to need more than `memory_budget`.

    Args:
        need: the estimate [bytes].
        what: the work and the inputs that size it, for the message.

    Raises:
        LimitError: naming ``what``, the estimate and the budget.
    """
    budget = memory_budget()
    if need > budget:
        raise LimitError(
            f"{what} would need about {_bytes(need)} of memory, more than the {_bytes(budget)} "
            f"({MEMORY_FRACTION:.0%} of this machine's {_bytes(machine_memory())}) a run may use"
        )


def _bytes(x: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if x < 1024 or unit == "PiB":
            return f"{x:.3g} {unit}"
        x /= 1024
    return f"{x:.3g} B"


def check_model(n_ropes: int, n_elements: int, labels: Mapping[str, str] | None = None) -> None:
    """Refuse more than ``MAX_ROPES`` ropes or ``MAX_ELEMENTS`` elements per rope.

    Raises:
        LimitError: naming ``n_ropes`` or ``n_elements`` (and its option, see ``labels``).
    """
    check_count(_label("n_ropes", labels), n_ropes, MAX_ROPES, "ropes")
    check_count(_label("n_elements", labels), n_elements, MAX_ELEMENTS, "elements per rope")


def check_lengths(values, name: str) -> None:
    """Refuse rope lengths above ``MAX_ROPE_LENGTH`` [m] (``values``: a number or an array)."""
    arr = np.asarray(values, dtype=float).ravel()
    if arr.size and np.nanmax(np.abs(arr), initial=0.0) > MAX_ROPE_LENGTH:
        worst = float(arr[np.nanargmax(np.abs(arr))])
        raise LimitError(f"{name} = {worst:g} m exceeds the longest rope of {MAX_ROPE_LENGTH:g} m (jaxhoist.limits)")


def profile_lengths(d: Mapping, where: str = "profile"):
    """(name, value) of every length in a profile's ``to_dict()`` (base profiles included)."""
    for key, value in d.items():
        if key in ("l0", "l_max", "length", "l"):
            yield f"{where}.{key}", value
        elif key == "base" and isinstance(value, Mapping):
            yield from profile_lengths(value, f"{where}.base")


def simulated_time(profile, cfg) -> float:
    """``cfg.t_end`` or the profile's ``duration`` [s], as a float (concrete profiles only)."""
    if cfg.t_end is not None:
        return float(cfg.t_end)
    with jax.ensure_compile_time_eval():
        return float(np.asarray(profile.duration))


#: Speed change [m/s] across two jumps of a(t) that counts as a real motion phase between them.
PHASE_SPEED_CHANGE = 1e-6


def check_phases(profile) -> None:
    """Refuse a motion phase shorter than ``jaxhoist.driver.MIN_PHASE`` in which the speed changes.

    Jumps of a(t) closer together than round-off are taken as one by the time stepping; when
    the speed changes between them (e.g. ``a_max = 1e12`` m/s^2: a 16 ps phase reaching 16 m/s)
    that would lose a velocity step, so it is refused here like any too short phase.

    Raises:
        LimitError: naming the phase, the speed change and the fix.
    """
    from .driver import MIN_PHASE

    with jax.ensure_compile_time_eval():
        jumps = np.sort(np.asarray(profile.jump_times, dtype=float).ravel())
        for j in np.flatnonzero(np.diff(jumps) < MIN_PHASE):  # usually none: no kinematics evaluated
            change = abs(float(profile.kinematics(jumps[j + 1])[1]) - float(profile.kinematics(jumps[j])[1]))
            if change > PHASE_SPEED_CHANGE or not math.isfinite(change):
                raise LimitError(
                    f"the motion has a phase of {jumps[j + 1] - jumps[j]:.3g} s (from t = {jumps[j]:.9g} "
                    f"s to {jumps[j + 1]:.9g} s) in which the speed changes by {change:.3g} m/s, shorter "
                    f"than the {MIN_PHASE:g} s the time stepping resolves; lengthen it (a smaller a_max "
                    "or deceleration)"
                )


def check_run(
    params, profile, cfg, designs: int = 1, chunk: int | None = None, labels: Mapping[str, str] | None = None
) -> None:
    """Refuse a run (or a sweep of ``designs``) beyond the limits of this module, in milliseconds.

    Checks ropes, elements, contact iterations, rope lengths, the number of steps (from
    ``cfg.t_end`` or the profile's duration over ``cfg.dt``), the number of designs and the
    estimated memory (`run_memory`) against `memory_budget`. Traced inputs are
    skipped (nothing concrete to check).

    Args:
        params: `jaxhoist.HoistParams`.
        profile: the motion profile.
        cfg: `jaxhoist.SolverConfig`.
        designs: designs of a sweep (1 for one run).
        chunk: designs simulated at once (a sweep's chunk size; default all).
        labels: field name -> command-line option, to name the option in messages.

    Raises:
        LimitError: naming the field (and option) and the limit.
        ValueError: a non-finite simulated time.
    """
    check_model(params.n_ropes, cfg.n_elements, labels)
    check_count(
        _label("contact_iterations", labels),
        cfg.contact_iterations,
        MAX_CONTACT_ITERATIONS,
        "contact iterations per step",
    )
    check_count(_label("designs", labels), designs, MAX_DESIGNS, "designs")
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(profile)):
        return
    for name, value in profile_lengths(profile.to_dict()):
        check_lengths(value, _label(name, labels))
    check_phases(profile)
    t_end = simulated_time(profile, cfg)
    which = _label("t_end", labels) if cfg.t_end is not None else "the profile's duration"
    if not math.isfinite(t_end):
        raise ValueError(f"{which} = {t_end:g} s is not finite")
    steps = t_end / cfg.dt
    if not steps <= MAX_STEPS:
        raise LimitError(
            f"{which} = {t_end:g} s is {steps:.3g} steps of {_label('dt', labels)} = {cfg.dt:g} s, "
            f"over the limit of {MAX_STEPS:,} steps (jaxhoist.limits); shorten it or enlarge dt"
        )
    check_count(_label("record_every", labels), cfg.record_every, MAX_STEPS, "steps per record")
    samples = int(steps) // cfg.record_every + 1
    need = run_memory(params.n_ropes, cfg.n_elements, samples, designs, chunk)
    what = (
        f"{designs} {'design' if designs == 1 else 'designs'} x {samples:,} recorded samples with "
        f"{params.n_ropes} ropes of {cfg.n_elements} elements (fewer designs, a shorter t_end or a longer "
        "recording interval need less)"
    )
    check_memory(need, what)
