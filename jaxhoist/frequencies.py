"""Natural frequencies of the frozen system (v = a = 0) at a given rope length (Figure 8)."""
from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import constraints as cons
from .assembly import Layout, assemble


class Modes(NamedTuple):
    """Undamped modes: ``freq_hz`` ``(m,)`` ascending and mode shapes ``(D, m)`` (full DOFs)."""

    freq_hz: jnp.ndarray
    shapes: jnp.ndarray


def _null_space(G):
    """Orthonormal basis ``(D, D - r)`` of {Q : G Q = 0} (G has full row rank r)."""
    _, _, vh = jnp.linalg.svd(G, full_matrices=True)
    return vh[G.shape[0]:].T


@partial(jax.jit, static_argnames=("n_elements",))
def modes(params, length, n_elements: int = 5) -> Modes:
    """All undamped modes of the frozen hoist at rope length ``length`` [m], every rope tight.

    Eliminates the constraints with a null-space basis Z of G, then solves the symmetric
    generalized problem Z^T K Z y = w^2 Z^T M Z y by Cholesky reduction.
    """
    layout = Layout(params.n_ropes, n_elements)
    sys_ = assemble(params, length, 0.0, 0.0, n_elements)
    Z = _null_space(cons.matrix(params, layout))
    Mr = Z.T @ sys_.M.dense() @ Z
    Kr = Z.T @ sys_.K.dense() @ Z
    Kr = 0.5 * (Kr + Kr.T)  # exactly symmetric at v = 0; remove round-off asymmetry
    L = jnp.linalg.cholesky(Mr)
    Linv = jax.scipy.linalg.solve_triangular(L, jnp.eye(L.shape[0]), lower=True)
    w2, y = jnp.linalg.eigh(Linv @ Kr @ Linv.T)
    shapes = Z @ (Linv.T @ y)
    return Modes(jnp.sqrt(jnp.maximum(w2, 0.0)) / (2 * jnp.pi), shapes)


def natural_frequencies(params, length, n_elements: int = 5, count: int | None = None):
    """Natural frequencies [Hz], ascending, of the frozen system at ``length`` [m].

    ``count`` keeps the lowest ones (default: all ``2k(2n-1) + 3``).
    """
    if not (isinstance(n_elements, int) and n_elements >= 1):
        raise ValueError(f"n_elements = {n_elements!r} is invalid; it must be an integer >= 1")
    f = modes(params, jnp.asarray(length, dtype=jnp.float64), n_elements).freq_hz
    if count is not None:
        if not (isinstance(count, int) and 1 <= count <= f.shape[0]):
            raise ValueError(f"count = {count!r} is invalid; it must be an integer in [1, {f.shape[0]}]")
        f = f[:count]
    return f
