"""Frozen-dataclass pytrees and boundary validation helpers (private)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, dataclass_transform

import jax
import jax.numpy as jnp
import numpy as np

#: The annotation of a numeric pytree field: a number or array on input, a float64 JAX array
#: after validation, a tracer inside transformations (so no narrower static type fits).
Leaf = Any


def static_field(**kwargs):
    """A dataclass field that is pytree metadata (hashable, never traced)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static_field))
def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass registered as a JAX pytree.

    Fields declared with `static_field` are metadata; the others are leaves.
    Unflattening bypasses ``__init__``/``__post_init__`` so that JAX transformations,
    which rebuild objects with tracers or placeholder leaves, never trigger validation.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))

    def flatten_with_keys(obj):
        children = tuple((jax.tree_util.GetAttrKey(k), getattr(obj, k)) for k in data)
        return children, tuple(getattr(obj, k) for k in meta)

    def flatten(obj):
        return tuple(getattr(obj, k) for k in data), tuple(getattr(obj, k) for k in meta)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for k, v in zip(meta, aux):
            object.__setattr__(obj, k, v)
        for k, v in zip(data, children):
            object.__setattr__(obj, k, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)

    def replace(self, **changes):
        """Return a copy with ``changes`` applied (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    cls.replace = replace
    return cls


def is_concrete(x: Any) -> bool:
    """True when ``x`` holds concrete values (not a tracer), so it can be validated."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def set_field(obj, name, value):
    object.__setattr__(obj, name, value)


def as_float(value, name: str):
    """Convert to a float64 array; a clear error for non-numeric, boolean or complex input."""
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise ValueError(f"{name} must be a real number or array of real numbers, got {value!r}")
    if isinstance(value, jax.core.Tracer):
        if jnp.iscomplexobj(value):
            raise TypeError(f"{name} is complex; it must be real")
        return jnp.asarray(value, dtype=jnp.float64)
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number or array of real numbers, got {value!r}") from exc
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} = {value!r} is complex; it must be real (the imaginary part would be dropped)")
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real number or array of real numbers, got {value!r}")
    return jnp.asarray(arr, dtype=jnp.float64)


def check(name: str, value, rule: str, ok) -> None:
    """Raise ``ValueError`` naming ``name``, ``value`` and ``rule`` unless ``ok(value)``.

    Skipped (never wrong) when ``value`` is traced.
    """
    if not is_concrete(value):
        return
    arr = np.asarray(value)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {_fmt(arr)} is not finite; it must be {rule}")
    if not bool(np.all(ok(arr))):
        raise ValueError(f"{name} = {_fmt(arr)} is out of range; it must be {rule}")


def _fmt(arr) -> str:
    arr = np.asarray(arr)
    if arr.ndim == 0:
        return f"{float(arr):g}"
    return "[" + ", ".join(f"{float(v):g}" for v in arr.ravel()) + "]"


def broadcast_rope(value, k: int, name: str):
    """Broadcast a scalar or ``(k,)`` value to a ``(k,)`` float64 array."""
    arr = as_float(value, name)
    if arr.ndim == 0:
        return jnp.broadcast_to(arr, (k,))
    if arr.shape != (k,):
        raise ValueError(
            f"{name} has shape {tuple(arr.shape)}; it must be a scalar or have shape ({k},), one value per rope"
        )
    return arr


def is_int_like(x: float) -> bool:
    return math.isfinite(x) and float(x).is_integer()
