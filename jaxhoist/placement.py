"""Where a sweep's designs run: the devices it shards over, the designs per compiled call,
each device's share of the batch, and a chunk of one design run as a single run."""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np


def sweep_devices(devices=None) -> tuple | None:
    """The devices a sweep shards its batch over; None for one device, unsharded.

    ``devices=None`` takes every device of the default backend (`jax.devices()`) of a
    single-process run: several GPUs, or several CPU devices (one per core, e.g. the
    ``jaxhoist`` command line's ``--cores``, or ``jax.config.update("jax_num_cpu_devices", N)``
    before the first JAX operation). A run with one device, and a multi-process run, stays on
    one device unless given ``devices`` explicitly. ``devices=jax.devices()[:1]`` forces one.
    """
    if devices is None:
        devices = jax.devices() if jax.process_count() == 1 else ()
    devices = tuple(devices)
    if len(devices) == 1 and devices[0] == jax.devices()[0]:
        return None  # the default device: the unsharded program
    return devices or None


#: Designs per device in one compiled call of a sweep by default (measured, 2 s runs of a
#: deviation sweep of 256 designs on 2 CPU cores: chunks of 32 per device 1.20 us per
#: design-step, of 16 per device 2.44 us, no faster than one core; 1 device: 32 per call
#: 2.5 us, 64 2.0 us, 128 1.7 us, noisy).
CHUNK_PER_DEVICE = 32


def default_chunk(devices=None) -> int:
    """Designs per compiled call by default: `CHUNK_PER_DEVICE` for each of the devices a sweep
    shards over (`sweep_devices`; one where it runs unsharded)."""
    devices = sweep_devices(devices)
    return CHUNK_PER_DEVICE * (len(devices) if devices else 1)


def per_design(axes, batched, replicated):
    """``axes`` (an in_axes pytree: 0 or None per leaf) with each 0 replaced by ``batched`` and
    each None by ``replicated``: a leaf's placement by whether it has the batch axis."""
    return jax.tree_util.tree_map(lambda a: replicated if a is None else batched, axes, is_leaf=lambda x: x is None)


def batch_mesh(devices) -> jax.sharding.Mesh:
    """The one-axis mesh (``"batch"``) of a sweep's devices."""
    return jax.sharding.Mesh(np.asarray(devices), ("batch",))


def on_devices(fn: Callable, devices, in_axes: tuple) -> Callable:
    """``fn`` (vmapped with ``in_axes``) run by each of ``devices`` on its share of the batch
    (None: ``fn`` itself, on the default device).

    Each device runs its own designs, vmapped, with no communication: under shard_map the
    rare branches' "any design" (frames.any_design, a psum over the vmapped axis) is over the
    device's designs. Sharded by jit alone, that psum became an all-reduce across the devices
    at every step, which made 16 designs on 2 CPU devices 1.7x slower than on one.
    """
    if not devices:
        return fn
    P = jax.sharding.PartitionSpec
    specs = tuple(per_design(a, P("batch"), P()) for a in in_axes)
    return jax.shard_map(fn, mesh=batch_mesh(devices), in_specs=specs, out_specs=P("batch"), check_vma=False)


def placer(devices) -> Callable:
    """``place(tree, axes)``: a chunk's inputs put on ``devices`` (None: left where they are),
    the leaves batched along ``axes`` (0) split across them, the others (None) replicated."""
    if not devices:
        return lambda tree, axes: tree
    mesh, P = batch_mesh(devices), jax.sharding.PartitionSpec
    batched, replicated = jax.sharding.NamedSharding(mesh, P("batch")), jax.sharding.NamedSharding(mesh, P())
    return lambda tree, axes: jax.tree_util.tree_map(
        lambda x, a: jax.device_put(x, per_design(a, batched, replicated)), tree, axes, is_leaf=lambda x: x is None
    )


def one_design(fn: Callable, in_axes: tuple) -> Callable:
    """``fn`` of one design applied to a chunk of one: the batch axis (of size 1) taken off the
    arguments' batched leaves (``in_axes`` 0, as for ``vmap``) and put back on every output.

    A chunk of one design then runs the program of a single run (`jaxhoist.simulate`'s: the
    stacked load, the looped factorisation, no explicit inverses), 1.6x faster than the batch
    forms vmapped over one design: a one-design sweep took 14.7 us a step instead of 23.2
    (simulate: 14.1; benchmarks/RESULTS.md).
    """

    def unbatched(tree, axes):  # axes: 0 (every leaf batched), or a pytree of 0 / None
        if isinstance(axes, int):
            return jax.tree_util.tree_map(lambda x: x[0], tree)
        return jax.tree_util.tree_map(lambda x, a: x if a is None else x[0], tree, axes, is_leaf=lambda x: x is None)

    def apply(*args):
        out = fn(*(unbatched(x, a) if a is not None else x for x, a in zip(args, in_axes, strict=True)))
        return jax.tree_util.tree_map(lambda x: x[None], out)

    return apply
