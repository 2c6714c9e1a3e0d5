"""Which leaves of a sweep's inputs carry the design axis, and what the designs share.

`batch_axes` reads the layout from the leaves' ranks; `share_uniform` unbatches every batched
leaf whose designs all hold the same value, so that ``vmap`` computes what depends on it once
for the whole batch instead of once per design; `layout` does both, as `jaxhoist.sweep` does
before compiling.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import deviation as deviation_module
from . import equaliser as equaliser_module
from .deviation import DriveDeviation
from .params import OPTIONAL_FIELDS, ROPE_FIELDS, SCALAR_FIELDS, HoistParams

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
    """Slice the batched leaves of ``tree`` at ``idx`` (an index or index array), on the host
    (NumPy: indexing a jax array op by op compiles a gather per shape): concrete, addressable
    leaves only, as `plan` and `chunk_inputs` have them."""
    return jax.tree_util.tree_map(
        lambda x, a: x if a is None else jnp.asarray(np.asarray(x)[idx]), tree, axes, is_leaf=lambda x: x is None
    )


def _uniform(x, B: int) -> bool:
    """Whether the ``B`` designs of a batched leaf ``(B, ...)`` hold bit for bit the same value."""
    rows = np.ascontiguousarray(np.asarray(x)).reshape(B, -1).view(np.uint8)
    return bool(np.all(rows == rows[:1]))


def share_uniform(params: HoistParams, deviations: DriveDeviation, p_axes, d_axes, B: int):
    """The inputs and in_axes of a batch (`batch_axes`) with every batched leaf whose ``B``
    designs hold the same value (bit for bit) unbatched: its first design's value, axis None.

    A parameter sweep built with ``jax.vmap`` (as the docs show) batches every leaf of
    ``HoistParams``, also those it does not vary. Under ``vmap`` whatever depends on
    unbatched leaves only (the constraint matrix, the terms of the element matrices without a
    varied field, ...) is computed once for the whole batch; when no parameter leaf stays
    batched the designs share their matrices and factorisations (the deviation sweep's path).
    The values are unchanged, so the results are those of the batched inputs (to round-off:
    XLA may order the arithmetic differently). Concrete leaves only (the sweep's inputs).
    When every batched leaf is uniform (B copies of one design) one leaf keeps its axis, a
    deviation field where one was batched (so that the parameters are shared).

    Returns:
        ``(params, deviations, p_axes, d_axes)``.
    """
    p_leaves, p_tree = jax.tree_util.tree_flatten(params)
    d_leaves, d_tree = jax.tree_util.tree_flatten(deviations)
    leaves = p_leaves + d_leaves
    # The axes in the inputs' own structure (one per leaf: a None field has none).
    axes = p_tree.flatten_up_to(p_axes) + d_tree.flatten_up_to(d_axes)  # type: ignore[attr-defined]
    batched = [j for j, a in enumerate(axes) if a is not None]
    if B > 1:
        varied = [j for j in batched if not _uniform(leaves[j], B)]
        # All uniform: keep the last batched leaf, a deviation field where one is batched (they
        # come after the parameters), so that the parameters are shared (one factorisation).
        keep = set(varied) or {max(batched)}
        for j in batched:
            if j not in keep:
                leaves[j], axes[j] = jnp.asarray(np.asarray(leaves[j])[0]), None
    n = len(p_leaves)
    return (
        jax.tree_util.tree_unflatten(p_tree, leaves[:n]),
        jax.tree_util.tree_unflatten(d_tree, leaves[n:]),
        jax.tree_util.tree_unflatten(p_tree, axes[:n]),
        jax.tree_util.tree_unflatten(d_tree, axes[n:]),
    )


def layout(params: HoistParams, deviations: DriveDeviation):
    """How `jaxhoist.sweep` lays out a batch: `batch_axes`, then `share_uniform`.

    Returns:
        ``(params, deviations, p_axes, d_axes, B)``.
    """
    p_axes, d_axes, B = batch_axes(params, deviations)
    return (*share_uniform(params, deviations, p_axes, d_axes, B), B)


def parameters_shared(p_axes) -> bool:
    """Whether no leaf of the parameters' in_axes ``p_axes`` is batched: every design then has
    the same matrices, factored once for the whole batch."""
    return all(a is None for a in jax.tree_util.tree_leaves(p_axes, is_leaf=lambda a: a is None))
