"""The scanned driver: initial state, checkpointed scans over records and steps, `simulate`."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ._pytree import is_concrete
from .checkpoints import checkpoint_plan, tree_bytes
from .compilation import LazyJit
from .deviation import DriveDeviation
from .frames import plans, prepare, steps_split
from .motion import is_profile
from .params import HoistParams
from .progress import COMPILING, Progress
from .recording import accumulate, interval_start, reduce_interval
from .result import Result, guard_gradients, raise_if_diverged
from .solver import SolverConfig
from .stepping import initial_state, sample, step

#: Jumps of a(t) closer together than this [s] (but not coincident) form a phase too short
#: to resolve: the one-sided limits of a(t) are taken 1e-9 s from each jump.
MIN_PHASE = 1e-6


#: Most steps whose plans (`jaxhoist.frames.plan`) are computed together: a record's
#: ``record_every`` steps, or the largest divisor of it not above this (bounded memory).
PLAN_GROUP_MAX = 50


def plan_group(every: int) -> int:
    """Steps planned together within a record of ``every`` steps (a divisor of ``every``)."""
    return max(g for g in range(1, min(every, PLAN_GROUP_MAX) + 1) if every % g == 0)


def start_impl(params, profile, dev, cfg: SolverConfig):
    """Initial state and its record (not jitted)."""
    ctx, dev = prepare(params, profile, dev, cfg)
    state = initial_state(params, profile, dev, cfg, ctx)
    return state, sample(params, profile, dev, cfg, ctx, state, jnp.float64(0.0))


def start_config(cfg: SolverConfig) -> SolverConfig:
    """``cfg`` without what the initial state does not depend on (the run's length, its
    recording and checkpoints, and a slack law other than "smooth"): runs that differ only there share
    `start`'s compiled program.

    The initial state is about a third of a run's compiled program (one descent: 2.6 of 7 s of
    compile, 229 of 515 fusions). A second and third run length then took 6.6-9.3 s to compile
    and run instead of 10.3-15.9 s (`simulate` and an 8-design `jaxhoist.sweep`, XLA's default
    flags, 2-core CPU, two rounds); the first about the same.
    """
    # At t = 0 every rope is tight: the slack law enters the initial state only when smooth
    # (the contact as a force), so "off" and "hard" share one program.
    d = SolverConfig()
    law = (
        {}
        if cfg.slack == "smooth"
        else {"slack": "hard", "temperature": d.temperature, "contact_iterations": d.contact_iterations}
    )
    return cfg.replace(t_end=None, record_every=1, record="point", checkpoint=d.checkpoint, **law)


#: `start_impl` jitted as a program that runs once per call (`jaxhoist.compilation`).
start_program = LazyJit(start_impl, static_argnames=("cfg",))


def start(params, profile, dev, cfg: SolverConfig):
    """`start_impl`, compiled once per `start_config` of ``cfg``."""
    return start_program(params, profile, dev, start_config(cfg))


def advance_impl(
    params,
    profile,
    dev,
    cfg: SolverConfig,
    state,
    n_records: int,
    first=0,
    batch_axis=None,
    shared: bool = False,
    split: bool = True,
    count=None,
):
    """Advance ``n_records`` recording intervals from record index ``first``.

    Checkpointed scans over records of ``record_every`` steps, whose time-dependent matrices and
    factorisations are computed ahead, vectorised over the steps (`plan_group`); the records
    in segments (`jaxhoist.checkpoints.checkpoint_plan`: one segment of all records, or
    nested segments of ~sqrt(n_records)). Forward runs compute the same values either way (to round-off);
    reverse-mode differentiation stores only the states at segment and record boundaries and
    recomputes the steps in between. The step index is scanned over (not carried), so time
    stays unbatched under ``vmap``.
    ``batch_axis``: the vmap axis name when this is one design of a batch (see
    `jaxhoist.frames.any_design`); ``shared``: the designs of that batch share the parameters
    (see `jaxhoist.frames.Context`); ``split``: some step may contain a jump of a(t)
    (`jaxhoist.frames.steps_split`; False leaves the split branch out of the program);
    ``count``: advance only the first ``count`` (traced, ``<= n_records``) of the
    ``n_records`` intervals, so that chunks of one compiled length cover a run of any length
    (the records past ``count`` are zeros; None: all).

    Returns:
        ``(final state, records)`` with records ``(n_records, ...)``.
    """
    ctx, dev = prepare(params, profile, dev, cfg, batch_axis, shared, split)
    every = cfg.record_every
    group = plan_group(every)

    def planned(i0):
        # Assembly and factorisation of ``group`` steps at once: a few large kernels instead of
        # a few per step (and unbatched across designs that share parameters).
        return plans(params, profile, dev, cfg, ctx, i0, group)

    def over_steps(body, carry, r):
        """Scan ``body(carry, (i, plan_i))`` over the ``every`` steps of record ``r``."""

        def one_group(c, g):
            i0 = r * every + g * group
            return jax.lax.scan(body, c, (i0 + jnp.arange(group), planned(i0)))

        if group == every:
            return one_group(carry, 0)
        return jax.lax.scan(one_group, carry, jnp.arange(every // group))

    def steps(s, r):
        return over_steps(lambda c, x: (step(params, profile, dev, cfg, ctx, c, x[0], x[1]), None), s, r)[0]

    def mean_steps(s, r):
        def body(carry, x):
            c, acc = carry
            i, pl = x
            c = step(params, profile, dev, cfg, ctx, c, i, pl)
            return (c, accumulate(acc, sample(params, profile, dev, cfg, ctx, c, (i + 1) * cfg.dt))), None

        zero = interval_start(jax.eval_shape(lambda: sample(params, profile, dev, cfg, ctx, s, 0.0)))
        (s, acc), _ = over_steps(body, (s, zero), r)
        return s, reduce_interval(acc, every)

    @jax.checkpoint
    def one_record(s, r):
        if cfg.record == "mean":
            return mean_steps(s, r)
        s = steps(s, r)
        return s, sample(params, profile, dev, cfg, ctx, s, ((r + 1) * every) * cfg.dt)

    batched = batch_axis is not None or count is not None
    seg, n_seg = checkpoint_plan(cfg.checkpoint, n_records, tree_bytes(state), batched)
    first = jnp.asarray(first, dtype=jnp.int64)
    index = first + jnp.arange(n_seg * seg, dtype=jnp.int64)
    padded = n_seg * seg != n_records or count is not None
    if padded:
        # Records past ``count`` (the padding of the last segment, the unused end of a chunk)
        # are skipped: a cond on an unbatched flag, so the one compiled segment serves all.
        stop = first + (n_records if count is None else jnp.minimum(count, n_records))
        blank = jax.tree_util.tree_map(
            lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(one_record, state, index[0])[1]
        )

        def maybe_record(s, r):
            return jax.lax.cond(r < stop, one_record, lambda s, r: (s, blank), s, r)

    def segment(s, rs):
        return jax.lax.scan(maybe_record if padded else one_record, s, rs)

    if n_seg > 1:  # one segment: its records' states are what reverse mode stores
        segment = jax.checkpoint(segment)

    state, recs = jax.lax.scan(segment, state, index.reshape(n_seg, seg))
    return state, jax.tree_util.tree_map(lambda x: x.reshape((n_seg * seg,) + x.shape[2:])[:n_records], recs)


advance = jax.jit(advance_impl, static_argnames=("cfg", "n_records", "split"))


def prepend(rec0, recs):
    """Records ``(n, ...)`` with the initial record ``rec0`` in front: ``(n + 1, ...)``."""
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b], axis=0), rec0, recs)


def finish_impl(rec0, recs) -> Result:
    """The run's `Result` from the initial record and the advanced ones (`prepend`, then
    `jaxhoist.result.guard_gradients`; not jitted)."""
    return guard_gradients(prepend(rec0, recs))


#: `finish_impl` in one compiled call (op by op it would be one small program per field).
finish = jax.jit(finish_impl)


def run_impl(
    params,
    profile,
    dev,
    cfg: SolverConfig,
    n_records: int,
    batch_axis=None,
    shared: bool = False,
    split: bool = True,
) -> Result:
    """The whole run (not jitted): initial record and ``n_records`` intervals.

    ``batch_axis``, ``shared``, ``split``: see `advance_impl`. Derivatives of the outputs are NaN
    when the run is invalid (`guard_gradients`).
    """
    state, rec0 = start_impl(params, profile, dev, cfg)
    _, recs = advance_impl(params, profile, dev, cfg, state, n_records, 0, batch_axis, shared, split)
    return finish_impl(rec0, recs)


run = jax.jit(run_impl, static_argnames=("cfg", "n_records", "split"))


def split_needed(profile, cfg: SolverConfig) -> bool:
    """`jaxhoist.frames.steps_split` over the run's steps (True when the length of the
    run is not known here)."""
    if cfg.t_end is None and not is_concrete(profile):
        return True
    return steps_split(profile, cfg.dt, simulated_time(profile, cfg))


def simulated_time(profile, cfg: SolverConfig) -> float:
    """``cfg.t_end``, or the profile's ``duration`` [s] (concrete profiles only)."""
    if cfg.t_end is not None:
        return cfg.t_end
    if not is_concrete(profile):
        raise ValueError("SolverConfig.t_end must be given when the profile is traced (under jit/vmap)")
    with jax.ensure_compile_time_eval():  # concrete leaves: evaluate now, even inside a trace
        return float(profile.duration)


def n_records(profile, cfg: SolverConfig) -> int:
    """Number of recorded intervals (samples minus one) for ``profile`` under ``cfg``."""
    t_end = simulated_time(profile, cfg)
    steps = t_end / cfg.dt
    if not math.isfinite(steps):
        raise ValueError(f"SolverConfig.t_end = {t_end:g} s over dt = {cfg.dt:g} s is not a finite number of steps")
    n_steps = int(round(steps))
    if abs(steps - n_steps) > 1e-6 * max(1.0, steps):
        raise ValueError(f"SolverConfig.t_end = {t_end:g} s is not a whole number of steps of dt = {cfg.dt:g} s")
    if n_steps % cfg.record_every:
        raise ValueError(
            f"the {n_steps} steps of t_end = {t_end:g} s are not a multiple of "
            f"SolverConfig.record_every = {cfg.record_every}"
        )
    return n_steps // cfg.record_every


def check_jumps(profile) -> None:
    """Refuse jumps of a(t) too close together to resolve (a phase shorter than ``MIN_PHASE``)."""
    if not is_concrete(profile):
        return
    with jax.ensure_compile_time_eval():
        jumps = np.sort(np.asarray(profile.jump_times, dtype=float).ravel())
    gaps = np.diff(jumps)
    short = (gaps > 1e-12 * max(1.0, float(jumps.max(initial=1.0)))) & (gaps < MIN_PHASE)
    if short.any():
        j = int(np.argmax(short))
        raise ValueError(
            f"the motion has a phase of {gaps[j]:.3g} s (from t = {jumps[j]:.9g} s to {jumps[j + 1]:.9g} s), "
            f"shorter than the {MIN_PHASE:g} s the time stepping resolves; lengthen it (e.g. a smaller a_max)"
        )


def check_inputs(params, profile, dev, cfg) -> None:
    """Types and shapes of the inputs of `simulate` (clear errors before tracing)."""
    if not isinstance(params, HoistParams):
        raise TypeError(f"params must be a HoistParams, got {type(params).__name__}")
    if not isinstance(dev, DriveDeviation):
        raise TypeError(f"deviation must be a DriveDeviation, got {type(dev).__name__}")
    if not isinstance(cfg, SolverConfig):
        raise TypeError(f"config must be a SolverConfig, got {type(cfg).__name__}")
    if not is_profile(profile):
        raise TypeError(f"profile must be a motion profile (jaxhoist.motion), got {type(profile).__name__}")
    dev.for_ropes(params.n_ropes)  # shape errors now, not inside the trace
    check_jumps(profile)
    from .limits import check_run  # limits imports this module's constants

    check_run(params, profile, cfg)


def simulate(
    params: HoistParams,
    profile,
    deviation: DriveDeviation,
    config: SolverConfig = SolverConfig(),  # noqa: B008  (frozen, hashable default)
    *,
    progress: bool = False,
) -> Result:
    """Simulate the hoist over ``config.t_end`` (default: the whole profile).

    Pure and jit/vmap/grad friendly (``config`` is static).

    Args:
        params: Ropes, conveyance and guides.
        profile: Motion l(t) (`jaxhoist.motion`).
        deviation: Drive deviation at the upper rope ends.
        config: Static solver choices.
        progress: Concrete inputs only: run in chunks that reuse one compiled function and
            print a progress line to stderr.

    Returns:
        The recorded `jaxhoist.Result` (``(steps, ...)`` fields).

    Raises:
        FloatingPointError: When a concrete run diverges (non-finite state or tensions beyond
            1000 x the static load), naming the first bad time. Inside ``jit`` it cannot
            raise: check ``Result.status`` / ``first_bad_time``.
    """
    check_inputs(params, profile, deviation, config)
    n_rec = n_records(profile, config)
    concrete = is_concrete((params, profile, deviation))
    if progress and concrete:
        res = run_chunked(params, profile, deviation, config, n_rec)
    else:
        res = run_checked(params, profile, deviation, config, split_needed(profile, config))
    if concrete:
        raise_if_diverged(res)
    return res


def run_checked(params, profile, dev, cfg: SolverConfig, split: bool) -> Result:
    """`simulate`'s run once its inputs are checked (`check_inputs`) and ``split``
    (`split_needed`) is known: also inside a program whose profile is traced, where neither
    can be found (``cfg.t_end`` must then be set)."""
    # Two programs, not `run`'s one: the initial state's is shared by every run length.
    state, rec0 = start(params, profile, dev, cfg)
    _, recs = advance(params, profile, dev, cfg, state, n_records(profile, cfg), split=split)
    return finish(rec0, recs)


def run_chunked(params, profile, dev, cfg: SolverConfig, n_rec: int, chunks: int = 20) -> Result:
    """`run` in about ``chunks`` compiled calls with a progress line between them."""
    size = max(1, math.ceil(n_rec / chunks))
    state, rec0 = start(params, profile, dev, cfg)
    parts, done = [], 0
    split = split_needed(profile, cfg)
    with Progress("simulating", n_rec) as bar:
        bar.phase(COMPILING)
        while done < n_rec:
            m = min(size, n_rec - done)
            # One compiled length for every chunk, the last one included (``count``).
            state, recs = advance(params, profile, dev, cfg, state, size, done, split=split, count=m)
            jax.block_until_ready(recs)
            parts.append(jax.tree_util.tree_map(lambda x, m=m: x[:m], recs))
            done += m
            bar.update(done, f"t = {done * cfg.record_every * cfg.dt:8.2f} s")
    recs = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0), *parts)
    return finish(rec0, recs)
