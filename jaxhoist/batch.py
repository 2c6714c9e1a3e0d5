"""Batch sweeps: many designs per jit-compiled, vmapped call (the initial states, then the run from
them), optionally sharded over devices."""

from __future__ import annotations

import concurrent.futures
import functools
import math
import threading
import warnings
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import deviation as deviation_module
from . import limits
from . import params as params_module
from .batching import AXIS, layout, parameters_shared, take
from .compilation import jit_quick
from .deviation import DriveDeviation
from .driver import advance_impl, check_inputs, finish_impl, n_records, split_needed, start_config, start_impl
from .params import HoistParams
from .placement import default_chunk, on_devices, one_design, placer, sweep_devices
from .progress import COMPILING, Progress
from .result import Result
from .solver import SolverConfig


class BatchProgram:
    """One chunk's jitted, vmapped simulation (`compiled_batch`): the initial states (``start``,
    a program shared by every run length, `batch_start`) and the run from them (``rest``),
    with the background compilation that `compile_ahead` may have started: a call waits for
    that compilation instead of repeating it."""

    def __init__(self, start: Callable, rest: jax.stages.Wrapped) -> None:
        self.start, self.rest = start, rest
        self.pending: concurrent.futures.Future | None = None

    def run(self, params, profile, deviations) -> Result:
        """The chunk's `Result` ``(chunk, ...)``."""
        state, rec0 = self.start(params, profile, deviations)
        return self.rest(params, profile, deviations, state, rec0)

    def compile(self, params, profile, deviations) -> None:
        """Compile both programs for inputs laid out as these (the start runs: its outputs, placed
        on the devices as a chunk's are, are the inputs the run's program is compiled for)."""
        state, rec0 = self.start(params, profile, deviations)
        self.rest.lower(params, profile, deviations, state, rec0).compile()

    def __call__(self, *args) -> Result:
        if self.pending is not None:
            # Its outcome is the jit cache's: on failure the call compiles again, and raises.
            concurrent.futures.wait([self.pending])
        return self.run(*args)


def batched(fn: Callable, in_axes: tuple, single: bool) -> Callable:
    """``fn`` of one design over a chunk: vmapped with the named axis `AXIS`, or (``single``: a
    chunk of one design) `one_design`."""
    return one_design(fn, in_axes) if single else jax.vmap(fn, in_axes=in_axes, axis_name=AXIS)


@functools.lru_cache(maxsize=32)
def batch_start(config, p_tree, p_leaves, d_tree, d_leaves, devices, single=False) -> Callable:
    """The jitted, vmapped initial states of a chunk, one program per
    `jaxhoist.driver.start_config`, batch layout and ``single`` (a chunk of one design,
    `one_design`), shared by every run length."""
    in_axes = (jax.tree_util.tree_unflatten(p_tree, p_leaves), None, jax.tree_util.tree_unflatten(d_tree, d_leaves))
    fn = batched(lambda p, prof, d: start_impl(p, prof, d, config), in_axes, single)
    return jit_quick(on_devices(fn, devices, in_axes))  # runs once per chunk (jaxhoist.compilation)


@functools.lru_cache(maxsize=32)
def compiled_batch(
    config, n_rec, p_tree, p_leaves, d_tree, d_leaves, devices, split=True, options=(), single=False
) -> BatchProgram:
    """One compiled, vmapped simulation per (config, length, batch layout, devices, XLA
    ``options`` of the run's program, `compile_options`, ``single``: a chunk of one design,
    run as a single run, `one_design`): reused across chunks and across calls (no re-tracing)."""
    p_axes = jax.tree_util.tree_unflatten(p_tree, p_leaves)
    d_axes = jax.tree_util.tree_unflatten(d_tree, d_leaves)
    # A named axis lets the rare branches (restarts, impacts) stay branches under vmap. With
    # unbatched parameters every design has the same matrices: factor them once, for all.
    axis, shared = (None, False) if single else (AXIS, parameters_shared(p_axes))

    def rest(p, prof, d, state, rec0):
        _, recs = advance_impl(p, prof, d, config, state, n_rec, 0, axis, shared, split)
        return finish_impl(rec0, recs)

    in_axes = (p_axes, None, d_axes, 0, 0)
    fn = batched(rest, in_axes, single)
    start = batch_start(start_config(config), p_tree, p_leaves, d_tree, d_leaves, devices, single)
    run = jax.jit(on_devices(fn, devices, in_axes), compiler_options={k: v for k, v, _ in options})
    return BatchProgram(start, run)


class Plan(NamedTuple):
    """How `sweep` runs a batch: the program of one chunk, the chunk size, the batch's inputs
    and layout (`jaxhoist.batching.layout`: uniform leaves unbatched) and how a chunk's
    inputs are placed on the devices."""

    program: BatchProgram
    chunk: int
    params: HoistParams
    deviations: DriveDeviation
    p_axes: object
    d_axes: object
    size: int
    shard: Callable


def compile_options(options) -> tuple:
    """``options`` (a dict of XLA option names and bool, int, float or str values, or None) as
    sorted ``(name, value, type name)`` triples: hashable, and True, 1 and 1.0 stay three keys
    (TypeError for anything else)."""
    if options is None:
        return ()
    ok = isinstance(options, dict) and all(
        isinstance(k, str) and isinstance(v, (bool, int, float, str)) for k, v in options.items()
    )
    if not ok:
        raise TypeError(f"compiler_options = {options!r} must be None or a dict of XLA option names and values")
    return tuple(sorted((k, v, type(v).__name__) for k, v in options.items()))


def plan(params, profile, deviations, config, devices, chunk_size, compiler_options=None) -> Plan:
    """Validate a batch (see `sweep`) and choose its chunk program (ValueError on bad input)."""
    params, deviations, p_axes, d_axes, B = layout(params, deviations)
    params_module.check_values(params)
    deviation_module.check_values(deviations)
    check_inputs(take(params, p_axes, 0), profile, take(deviations, d_axes, 0), config)
    # Both from the caller's ``devices``: resolved twice, ``jax.devices()[:1]`` (None once
    # resolved) would read as "every device" the second time.
    chunk_size = default_chunk(devices) if chunk_size is None else chunk_size
    devices = sweep_devices(devices)
    n_dev = len(devices) if devices else 1
    if not (isinstance(chunk_size, int) and not isinstance(chunk_size, bool) and chunk_size >= 1):
        raise ValueError(f"chunk_size = {chunk_size!r} must be an integer >= 1")
    limits.check_run(take(params, p_axes, 0), profile, config, designs=B, chunk=chunk_size)
    n_rec = n_records(profile, config)
    chunk = min(chunk_size, B)
    chunk = int(math.ceil(chunk / n_dev) * n_dev)  # a multiple of the device count
    is_none = lambda x: x is None
    p_leaves, p_tree = jax.tree_util.tree_flatten(p_axes, is_leaf=is_none)
    d_leaves, d_tree = jax.tree_util.tree_flatten(d_axes, is_leaf=is_none)
    axes_key = (p_tree, tuple(p_leaves), d_tree, tuple(d_leaves))
    options = compile_options(compiler_options)
    # A chunk of one design (a multiple of the device count: one device) runs as a single run.
    program = compiled_batch(config, n_rec, *axes_key, devices, split_needed(profile, config), options, chunk == 1)
    return Plan(program, chunk, params, deviations, p_axes, d_axes, B, placer(devices))


def chunk_inputs(pl: Plan, first: int):
    """The ``(params, deviations)`` of the chunk that starts at design ``first``, placed on the
    devices; the last chunk is padded with the last design."""
    idx = np.minimum(np.arange(first, first + pl.chunk), pl.size - 1)
    p, d = take(pl.params, pl.p_axes, idx), take(pl.deviations, pl.d_axes, idx)
    return pl.shard(p, pl.p_axes), pl.shard(d, pl.d_axes)


def compile_ahead(
    params: HoistParams,
    profile,
    deviations: DriveDeviation,
    config: SolverConfig = SolverConfig(),  # noqa: B008  (frozen, hashable default)
    devices=None,
    chunk_size: int | None = None,
    compiler_options: dict | None = None,
) -> concurrent.futures.Future:
    """Compile the programs that a `sweep` of these inputs runs, in a background thread.

    The initial states' program is compiled and run on the first chunk (it is cheap; its
    outputs are the inputs the run's program is compiled for), then the run's program is
    compiled. Only the layout matters (which leaves are batched, B, the shapes, ``config``,
    the profile's kind), not the values: a later `sweep` of inputs laid out the same way runs
    without compiling, and one that starts while this compilation is in flight waits for it.
    Use it to compile while something else runs (e.g. the next study's sweep while this
    one's results are analysed). The arguments are `sweep`'s, validated now as `sweep`
    validates them (ValueError).

    Returns:
        A `concurrent.futures.Future` that completes (result None) when the program is
        compiled; a compilation error is its exception (and the `sweep` raises it too).
    """
    pl = plan(params, profile, deviations, config, devices, chunk_size, compiler_options)
    pending = pl.program.pending
    if pending is not None and not (pending.done() and pending.exception() is not None):
        return pending  # compiled, or in flight (a failed compilation is tried again)
    p, d = chunk_inputs(pl, 0)
    future: concurrent.futures.Future = concurrent.futures.Future()

    def work():
        try:
            pl.program.compile(p, profile, d)
            future.set_result(None)
        except BaseException as err:  # handed to whoever waits on the future
            future.set_exception(err)

    pl.program.pending = future
    threading.Thread(target=work, name="jaxhoist-compile-ahead", daemon=True).start()
    return future


def sweep(
    params: HoistParams,
    profile,
    deviations: DriveDeviation,
    config: SolverConfig = SolverConfig(),  # noqa: B008  (frozen, hashable default)
    devices=None,
    chunk_size: int | None = None,
    progress: bool = False,
    compiler_options: dict | None = None,
) -> Result:
    """Simulate a batch of designs.

    Any leaf of ``params`` / ``deviations`` may carry a leading batch axis of size B (see
    `jaxhoist.batching.batch_axes`); a batched leaf whose B values are all the same runs
    unbatched (`jaxhoist.batching.share_uniform`: what depends on it only is computed once,
    and designs whose parameters agree share their factorisations). The batch runs in chunks
    of ``chunk_size`` designs (bounding memory), each one vmapped, jit-compiled call of two
    programs (the initial states, shared by every run length, then the run from them; compiled
    once). Batched values are validated concretely (the same rules as the constructors).
    Results equal one-at-a-time `jaxhoist.simulate` to round-off. A diverged design does not
    raise: it is flagged in ``Result.status`` (with a warning).

    Args:
        params: Hoist parameters, possibly with batched leaves.
        profile: Motion profile (shared by all designs).
        deviations: Drive deviations, possibly with batched ``(B, k)`` fields.
        config: Static solver choices.
        devices: JAX devices over which each chunk's batch axis is sharded (a Mesh and
            NamedSharding). Default: every device of a single-process run (`sweep_devices`:
            several GPUs, or one CPU device per core where the CPU devices were set up, as
            the command line does; on 2 cores a 256-design deviation sweep ran 1.8-2.2x faster, a
            64-design parameter sweep 1.6-1.9x). ``jax.devices()[:1]`` forces one. The same code
            runs multi-host after ``jax.distributed.initialize()`` with ``devices=jax.devices()``.
        chunk_size: Designs per compiled call (rounded up to a multiple of the device count);
            default `jaxhoist.placement.CHUNK_PER_DEVICE` (32) per device. It bounds the memory of a call.
            A chunk of one design runs `jaxhoist.simulate`'s program (`jaxhoist.placement.one_design`).
        progress: Print a progress line to stderr.
        compiler_options: XLA options of the run's program (``jax.jit``'s; None: XLA's
            defaults), e.g. `jaxhoist.compilation.quick_options()` for a sweep that runs about as
            long as it compiles (see `jaxhoist.compilation`). The initial states' program
            always takes those.

    Returns:
        A `jaxhoist.Result` with a leading batch axis ``(B, ...)`` on every field.
    """
    pl = plan(params, profile, deviations, config, devices, chunk_size, compiler_options)
    B, chunk = pl.size, pl.chunk
    parts = []
    with Progress("sweep", B, enabled=progress) as bar:
        bar.phase(f"0/{B} designs, {COMPILING}")
        for first in range(0, B, chunk):
            p, d = chunk_inputs(pl, first)
            out = pl.program(p, profile, d)
            keep = min(chunk, B - first)
            parts.append(jax.tree_util.tree_map(lambda x, keep=keep: np.asarray(x)[:keep], out))
            bar.update(min(first + chunk, B), f"{min(first + chunk, B)}/{B} designs")
    host = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *parts)
    res = jax.tree_util.tree_map(jnp.asarray, host)
    bad = np.where(~np.all(host.valid, axis=-1))[0]  # Result.status != 0, on the host
    if bad.size:
        # One diverged design must not discard the others: flag it (Result.status) and warn.
        times = np.asarray(res.first_bad_time)[bad]
        warnings.warn(
            f"{bad.size} of {B} designs diverged (indices {bad[:10].tolist()}, first at t = "
            f"{times[:10].round(3).tolist()} s); see Result.status and Result.first_bad_time",
            RuntimeWarning,
            stacklevel=2,
        )
    return res
