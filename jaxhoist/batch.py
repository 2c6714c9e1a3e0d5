"""Batch sweeps: many designs in one jit-compiled, vmapped call, optionally sharded over devices."""

from __future__ import annotations

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from . import deviation as deviation_module
from . import equaliser as equaliser_module
from . import limits
from . import params as params_module
from .deviation import DriveDeviation
from .driver import check_inputs, n_records, run_impl, split_needed
from .params import OPTIONAL_FIELDS, ROPE_FIELDS, SCALAR_FIELDS, HoistParams
from .progress import Progress
from .result import Result
from .solver import SolverConfig

#: Name of the vmapped design axis (lets rare branches stay branches, see frames.any_design).
AXIS = "designs"


def batch_axes(params: HoistParams, deviations: DriveDeviation):
    """in_axes pytrees (0 or None per leaf) and the batch size B, from the leaves' ranks.

    Unambiguous by rank, never by comparing a length with k: a rope field of ``params`` (and a
    per-cylinder field of its equaliser) is batched when it is 2-d ``(B, k)``, a scalar field
    (and ``Equaliser.circuit_stiffness``) when it is 1-d ``(B,)``; a deviation field when it
    is 2-d ``(B, k)`` (1-d deviation fields are per rope).

    Raises:
        ValueError: For a leaf of the wrong rank, disagreeing batch sizes, or no batched leaf.
    """
    sizes: dict[str, int] = {}
    p_axes: dict[str, int | None] = {}
    # Optional per-rope fields (breaking_force), when given, batch like the rope fields.
    present = [n for n in OPTIONAL_FIELDS if getattr(params, n) is not None]
    fields = [
        (f"HoistParams.{name}", getattr(params, name), name not in SCALAR_FIELDS)
        for name in ROPE_FIELDS + SCALAR_FIELDS + tuple(present)
    ]
    if params.equaliser is not None:
        eq = params.equaliser
        fields += [
            (f"Equaliser.{name}", getattr(eq, name), name in equaliser_module.CYLINDER_FIELDS)
            for name in equaliser_module.FIELDS
            if getattr(eq, name) is not None
        ]
    for label, x, per_rope in fields:
        expected = 1 if per_rope else 0
        if x.ndim == expected + 1:
            p_axes[label] = 0
            sizes[label] = x.shape[0]
        elif x.ndim == expected:
            p_axes[label] = None
        else:
            raise ValueError(
                f"{label} has shape {x.shape}; expected {'(k,)' if expected else '()'} or with one leading batch axis"
            )
    d_axes: dict[str, int | None] = {}
    for name in deviation_module.FIELDS:
        x = getattr(deviations, name)
        d_axes[name] = 0 if x.ndim == 2 else None
        if x.ndim == 2:
            sizes[f"DriveDeviation.{name}"] = x.shape[0]
    if len(set(sizes.values())) > 1:
        raise ValueError(f"batched leaves disagree on the batch size: {sizes}")
    if not sizes:
        raise ValueError(
            "nothing to sweep: no leaf of params or deviations has a leading batch axis "
            "(deviation fields need shape (B, k), params rope fields (B, k), scalar fields (B,))"
        )
    B = next(iter(sizes.values()))
    pa = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(params), [p_axes[n] for n in leaf_labels(params)])
    da = jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(deviations), [d_axes[n] for n in deviation_module.FIELDS]
    )
    return pa, da, B


def leaf_labels(params: HoistParams) -> list[str]:
    """``"HoistParams.<field>"`` or ``"Equaliser.<field>"`` of each leaf of ``params``, in order."""
    out = []
    for path, _ in jax.tree_util.tree_flatten_with_path(params)[0]:
        nested = len(path) > 1 and path[0].name == "equaliser"
        out.append(f"Equaliser.{path[1].name}" if nested else f"HoistParams.{path[0].name}")
    return out


def take(tree, axes, idx):
    """Slice the batched leaves of ``tree`` at ``idx`` (an index or index array)."""
    return jax.tree_util.tree_map(lambda x, a: x if a is None else x[idx], tree, axes, is_leaf=lambda x: x is None)


@functools.lru_cache(maxsize=32)
def compiled_batch(config, n_rec, p_tree, p_leaves, d_tree, d_leaves, devices, split=True):
    """One compiled, vmapped simulation per (config, length, batch layout, devices): reused
    across chunks and across calls (no re-tracing)."""
    p_axes = jax.tree_util.tree_unflatten(p_tree, p_leaves)
    d_axes = jax.tree_util.tree_unflatten(d_tree, d_leaves)
    # A named axis lets the rare branches (restarts, impacts) stay branches under vmap. With
    # unbatched parameters every design has the same matrices: factor them once, for all.
    shared = all(a is None for a in p_leaves)
    fn = jax.vmap(
        lambda p, prof, d: run_impl(p, prof, d, config, n_rec, batch_axis=AXIS, shared=shared, split=split),
        in_axes=(p_axes, None, d_axes),
        axis_name=AXIS,
    )
    if devices:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        return jax.jit(fn, out_shardings=jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))
    return jax.jit(fn)


def sweep(
    params: HoistParams,
    profile,
    deviations: DriveDeviation,
    config: SolverConfig = SolverConfig(),  # noqa: B008  (frozen, hashable default)
    devices=None,
    chunk_size: int = 32,
    progress: bool = False,
) -> Result:
    """Simulate a batch of designs.

    Any leaf of ``params`` / ``deviations`` may carry a leading batch axis of size B (see
    `batch_axes`). The batch runs in chunks of ``chunk_size`` designs (bounding memory),
    each one vmapped, jit-compiled call (compiled once). Batched values are validated
    concretely (the same rules as the constructors). Results equal one-at-a-time
    `jaxhoist.simulate` to round-off. A diverged design does not raise: it is flagged
    in ``Result.status`` (with a warning).

    Args:
        params: Hoist parameters, possibly with batched leaves.
        profile: Motion profile (shared by all designs).
        deviations: Drive deviations, possibly with batched ``(B, k)`` fields.
        config: Static solver choices.
        devices: JAX devices over which each chunk's batch axis is sharded (a Mesh and
            NamedSharding); the same code runs multi-host after ``jax.distributed.initialize()``
            with ``devices=jax.devices()``.
        chunk_size: Designs per compiled call (rounded up to a multiple of the device count).
        progress: Print a progress line to stderr.

    Returns:
        A `jaxhoist.Result` with a leading batch axis ``(B, ...)`` on every field.
    """
    p_axes, d_axes, B = batch_axes(params, deviations)
    params_module.check_values(params)
    deviation_module.check_values(deviations)
    check_inputs(take(params, p_axes, 0), profile, take(deviations, d_axes, 0), config)
    limits.check_run(take(params, p_axes, 0), profile, config, designs=B, chunk=chunk_size)
    n_rec = n_records(profile, config)
    if not (isinstance(chunk_size, int) and not isinstance(chunk_size, bool) and chunk_size >= 1):
        raise ValueError(f"chunk_size = {chunk_size!r} must be an integer >= 1")
    n_dev = len(devices) if devices else 1
    chunk = min(chunk_size, B)
    chunk = int(math.ceil(chunk / n_dev) * n_dev)  # a multiple of the device count
    is_none = lambda x: x is None
    pl, pt = jax.tree_util.tree_flatten(p_axes, is_leaf=is_none)
    dl, dtree = jax.tree_util.tree_flatten(d_axes, is_leaf=is_none)
    split = split_needed(profile, config)
    fn = compiled_batch(config, n_rec, pt, tuple(pl), dtree, tuple(dl), tuple(devices) if devices else None, split)
    if devices:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        batched = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())

        def shard(tree, axes):
            return jax.tree_util.tree_map(
                lambda x, a: jax.device_put(x, replicated if a is None else batched), tree, axes, is_leaf=is_none
            )
    else:

        def shard(tree, axes):
            return tree

    parts = []
    with Progress("sweep", B, enabled=progress) as bar:
        for first in range(0, B, chunk):
            idx = np.minimum(np.arange(first, first + chunk), B - 1)  # pad the last chunk with the last design
            out = fn(shard(take(params, p_axes, idx), p_axes), profile, shard(take(deviations, d_axes, idx), d_axes))
            keep = min(chunk, B - first)
            parts.append(jax.tree_util.tree_map(lambda x, keep=keep: np.asarray(x)[:keep], out))
            bar.update(min(first + chunk, B), f"{min(first + chunk, B)}/{B} designs")
    res = jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.concatenate(xs, axis=0)), *parts)
    bad = np.where(np.asarray(res.status) != 0)[0]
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
