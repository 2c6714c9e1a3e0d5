"""Batch sweeps: many designs in one jit-compiled, vmapped call, optionally sharded over devices."""
from __future__ import annotations

import functools
import math
import sys
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .deviation import DriveDeviation
from .params import ROPE_FIELDS, SCALAR_FIELDS, HoistParams
from .simulate import Result, SolverConfig, _check_inputs, _run_impl, n_records


def _batch_axes(params: HoistParams, deviations: DriveDeviation):
    """in_axes pytrees (0 or None per leaf) and the batch size B.

    A params leaf is batched when it has one more dimension than expected ((k,) rope fields,
    () scalars); a deviation leaf when it is 2-d ``(B, k)``, or 1-d of length B once B is
    known from another leaf (``jax.vmap(lambda x: DriveDeviation.paper(xi=x))(xs)`` gives
    ``xi`` ``(B, k)`` and ``kappa_s`` ``(B,)``).
    """
    sizes = set()
    p_axes = {}
    for name in ROPE_FIELDS + SCALAR_FIELDS:
        x = getattr(params, name)
        expected = 1 if name in ROPE_FIELDS else 0
        if x.ndim == expected + 1:
            p_axes[name] = 0
            sizes.add(x.shape[0])
        elif x.ndim == expected:
            p_axes[name] = None
        else:
            raise ValueError(f"HoistParams.{name} has shape {x.shape}; expected {'(k,)' if expected else '()'} "
                             f"or with one leading batch axis")
    d_axes = {}
    for name in ("kappa_s", "lobes", "alpha", "xi"):
        x = getattr(deviations, name)
        if x.ndim == 2:
            d_axes[name] = 0
            sizes.add(x.shape[0])
        elif x.ndim > 2:
            raise ValueError(f"DriveDeviation.{name} has shape {x.shape}; expected (), (k,) or (B, k)")
    if len(sizes) > 1:
        raise ValueError(f"batched leaves disagree on the batch size: {sorted(sizes)}")
    B = sizes.pop() if sizes else None
    for name in ("kappa_s", "lobes", "alpha", "xi"):
        if name not in d_axes:
            x = getattr(deviations, name)
            d_axes[name] = 0 if (x.ndim == 1 and B is not None and x.shape[0] == B) else None
    if B is None:
        raise ValueError("nothing to sweep: no leaf of params or deviations has a leading batch axis")
    pa = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(params),
                                      [p_axes[n] for n in _leaf_names(params)])
    da = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(deviations),
                                      [d_axes[n] for n in ("kappa_s", "lobes", "alpha", "xi")])
    return pa, da, B


def _leaf_names(params):
    return [path[0].name for path, _ in jax.tree_util.tree_flatten_with_path(params)[0]]


def _take(tree, axes, idx):
    """Slice the batched leaves of ``tree`` at ``idx`` (an index array)."""
    return jax.tree_util.tree_map(lambda x, a: x if a is None else x[idx], tree, axes,
                                  is_leaf=lambda x: x is None)


_AXIS = "designs"


@functools.lru_cache(maxsize=32)
def _compiled(config, n_rec, p_tree, p_leaves, d_tree, d_leaves, devices):
    """One compiled, vmapped simulation per (config, length, batch layout, devices): reused
    across chunks and across calls (no re-tracing)."""
    p_axes = jax.tree_util.tree_unflatten(p_tree, p_leaves)
    d_axes = jax.tree_util.tree_unflatten(d_tree, d_leaves)
    # A named axis lets the rare branches (restarts, impacts) stay branches under vmap.
    run = jax.vmap(lambda p, prof, d: _run_impl(p, prof, d, config, n_rec, batch_axis=_AXIS),
                   in_axes=(p_axes, None, d_axes), axis_name=_AXIS)
    if devices:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        return jax.jit(run, out_shardings=jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))
    return jax.jit(run)


def sweep(params: HoistParams, profile, deviations: DriveDeviation, config: SolverConfig = SolverConfig(),
          devices=None, chunk_size: int = 32, progress: bool = False) -> Result:
    """Simulate a batch of designs: returns a ``Result`` with a leading batch axis ``(B, ...)``.

    Any leaf of ``params`` / ``deviations`` may carry a leading batch axis of size B (see
    :func:`_batch_axes`). The batch runs in chunks of ``chunk_size`` designs (bounding memory;
    the default 32 because one 64-design vmapped call stalled in XLA's CPU runtime here),
    each one vmapped, jit-compiled call (compiled once). ``devices``: a list of JAX devices
    over which each chunk's batch axis is sharded (``jax.sharding`` Mesh + NamedSharding); the
    same code runs multi-host after ``jax.distributed.initialize()`` with
    ``devices=jax.devices()``. Results equal one-at-a-time :func:`jaxhoist.simulate` to round-off.
    A diverged design does not raise: it is flagged in ``Result.status`` (with a warning).
    """
    p_axes, d_axes, B = _batch_axes(params, deviations)
    probe_p = _take(params, p_axes, 0)
    probe_d = _take(deviations, d_axes, 0)
    _check_inputs(probe_p, profile, probe_d, config)
    n_rec = n_records(profile, config)
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size = {chunk_size!r} must be an integer >= 1")
    n_dev = len(devices) if devices else 1
    chunk = min(chunk_size, B)
    chunk = int(math.ceil(chunk / n_dev) * n_dev)  # a multiple of the device count
    is_none = lambda x: x is None  # noqa: E731
    pl, pt = jax.tree_util.tree_flatten(p_axes, is_leaf=is_none)
    dl, dt_ = jax.tree_util.tree_flatten(d_axes, is_leaf=is_none)
    fn = _compiled(config, n_rec, pt, tuple(pl), dt_, tuple(dl), tuple(devices) if devices else None)
    if devices:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        batched = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        shard = lambda tree, axes: jax.tree_util.tree_map(  # noqa: E731
            lambda x, a: jax.device_put(x, replicated if a is None else batched), tree, axes,
            is_leaf=lambda x: x is None)
    else:
        shard = lambda tree, axes: tree  # noqa: E731
    parts, t0 = [], time.perf_counter()
    for start in range(0, B, chunk):
        idx = np.arange(start, start + chunk)
        idx = np.minimum(idx, B - 1)  # pad the last chunk by repeating the last design
        out = fn(shard(_take(params, p_axes, idx), p_axes), profile, shard(_take(deviations, d_axes, idx), d_axes))
        out = jax.tree_util.tree_map(lambda x: np.asarray(x)[: min(chunk, B - start)], out)
        parts.append(out)
        if progress:
            done = min(start + chunk, B)
            sys.stderr.write(f"\rsweep: {done}/{B} designs  elapsed {time.perf_counter() - t0:6.1f} s")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    res = jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.concatenate(xs, axis=0)), *parts)
    bad = np.where(np.asarray(res.status) != 0)[0]
    if bad.size:
        # One diverged design must not discard the others: flag it (Result.status) and warn.
        times = np.asarray(res.first_bad_time)[bad]
        warnings.warn(f"{bad.size} of {B} designs diverged (indices {bad[:10].tolist()}, first at t = "
                      f"{times[:10].round(3).tolist()} s); see Result.status and Result.first_bad_time",
                      RuntimeWarning, stacklevel=2)
    return res
