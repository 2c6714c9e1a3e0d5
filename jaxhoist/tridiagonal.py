"""Small-block linear algebra without LAPACK: block-tridiagonal cyclic reduction, split into a
factorisation and its application, and small dense solves by Gauss-Jordan.

Layout: "entries major". A batch of small matrices is an array ``(p, q, *batch)``: the matrix
indices come first and every batch axis (ropes, time steps, ...) is minor, so each elementwise
operation runs over long contiguous batch rows and vectorises. (The usual ``(*batch, p, q)``
layout puts the 4-wide matrix axes innermost, where XLA's CPU code for multiply-reduce was
measured 4-40x slower.) Block-tridiagonal systems are ``(m, s, r, *batch)``: block index,
row, column, batch.

Nothing here calls LAPACK: under ``vmap`` inside ``lax.scan`` a batched LAPACK LU (``getrf``)
can wait for XLA's intra-op thread pool from inside that pool and hang. The factorisation
depends on the matrix only: under ``vmap`` it stays unbatched whenever the matrix is (designs
that share parameters), and one factorisation serves any number of right-hand sides.
"""

from __future__ import annotations

import functools
import operator
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp

BARRIERS = bool(int(os.environ.get("JH_BARRIER", "1")))


def mm(a, b, unroll: bool = False):
    """Batched small matrix product, entries major: ``(p, q, *b) x (q, r, *b) -> (p, r, *b)``.

    Batch axes broadcast (one factor against many right-hand sides). ``unroll``: write the
    contraction as q multiply-adds, one fused elementwise loop: 3-9x faster on XLA's CPU
    backend than the multiply-reduce at these sizes (measured), for ~6x the program size:
    for the hot, vectorised factorisations; the compact form everywhere else.
    """
    if not unroll:
        return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)
    out = a[:, 0, None] * b[None, 0]
    for q in range(1, a.shape[1]):
        out = out + a[:, q, None] * b[None, q]
    return out


def unrolled_sum(x, axis):
    """``jnp.sum(x, axis)`` over short, static axes (an int or a tuple) as a chain of adds.

    XLA's CPU backend hands small multiply-reduce patterns to a library (YNNPACK) call that,
    under ``vmap``, costs 20-100 us per call however few the flops; added up slice by slice
    they stay one fused loop. For the per-step contractions of the structured solve over a
    rope's 2 end DOFs, 4 block entries or k ropes (a 256-design deviation sweep ran 1.6x
    faster with them; the two programs side by side in one process, 2-core CPU).
    """
    axes = sorted({a % x.ndim for a in ((axis,) if isinstance(axis, int) else axis)}, reverse=True)
    for a in axes:
        parts = [jax.lax.index_in_dim(x, i, a, keepdims=False) for i in range(x.shape[a])]
        x = functools.reduce(operator.add, parts)
    return x


def mm_blocks(a, b, unroll: bool = False):
    """`mm` for each block of a tridiagonal: ``(m, p, q, *b) x (m, q, r, *b) -> (m, p, r, *b)``."""
    if not unroll:
        return jnp.sum(a[:, :, :, None] * b[:, None, :, :], axis=2)
    out = a[:, :, 0, None] * b[:, None, 0]
    for q in range(1, a.shape[2]):
        out = out + a[:, :, q, None] * b[:, None, q]
    return out


def materialize(tree):
    """The arrays of ``tree`` unchanged, but computed once into memory.

    XLA's CPU fusion duplicates chains of cheap elementwise ops into every consumer; across the
    levels of cyclic reduction that recomputation grows geometrically (measured: 3 levels cost
    30x one). A division by a run-time 1 is "expensive" to XLA, so it is never duplicated: the
    producer chain is fused into it once and its result is stored. (``optimization_barrier``
    is removed before fusion on CPU and does not help.)
    """
    leaves, tdef = jax.tree_util.tree_flatten(tree)
    one = jnp.exp(0.0 * leaves[0].reshape(-1)[0])  # 1 at run time, not a constant to XLA
    return jax.tree_util.tree_unflatten(tdef, [x / one for x in leaves])


def _unit(s, i, ndim, dtype):
    """Column ``i`` of the identity, shaped ``(s, 1, 1, ...)`` for ``ndim`` dimensions."""
    return (jnp.arange(s) == i).astype(dtype).reshape((s,) + (1,) * (ndim - 1))


def gauss_jordan(A, B):
    """Solve ``A X = B`` for batches of small matrices by Gauss-Jordan elimination, no pivoting.

    Args:
        A: ``(s, s, *batch)``; every leading principal minor must be safely non-zero
            (diagonally dominant or positive-definite-like: rope blocks, Schur complements with
            a mass or an end stiffness on the diagonal).
        B: ``(s, r, *batch)`` (batch axes broadcast against A's).

    Returns:
        X ``(s, r, *batch)``: ``s`` steps of vectorised elementwise work.
    """
    s = A.shape[0]
    shape = jnp.broadcast_shapes(A.shape[2:], B.shape[2:])
    M = jnp.concatenate([jnp.broadcast_to(A, A.shape[:2] + shape), jnp.broadcast_to(B, B.shape[:2] + shape)], axis=1)
    for i in range(s):
        pivot = M[i : i + 1] / M[i : i + 1, i : i + 1]
        M = M - (M[:, i : i + 1] - _unit(s, i, M.ndim, M.dtype)) * pivot
    return M[:, s:]


def _gauss_jordan_blocks(A, B):
    """`gauss_jordan` on every block: ``(h, s, s, *b)``, ``(h, s, r, *b)`` -> ``(h, s, r, *b)``."""
    s = A.shape[1]
    M = jnp.concatenate([A, B], axis=2)
    for i in range(s):
        pivot = M[:, i : i + 1] / M[:, i : i + 1, i : i + 1]
        M = M - (M[:, :, i : i + 1] - _unit(s, i, M.ndim - 1, M.dtype)) * pivot
    return M[:, :, s:]


def identity(s, batch, dtype=jnp.float64):
    """Identity matrices ``(s, s, *batch)``."""
    return jnp.broadcast_to(jnp.eye(s, dtype=dtype).reshape((s, s) + (1,) * len(batch)), (s, s) + tuple(batch))


def solve_pivoted(A, B):
    """Solve ``A X = B`` for batches of small matrices by Gaussian elimination with partial
    pivoting and back substitution (LU, as LAPACK's getrf/getrs, written out).

    For bordered (saddle-point) systems whose leading minors may vanish, e.g. a Schur block
    that is singular on its own and made regular by the border rows (an equaliser's pistons
    at the static start: K has no stiffness on them, the volume row fixes them). Row swaps are
    one-hot updates: elementwise, vectorised, no LAPACK. (Gauss-Jordan with pivoting loses
    several digits on such systems; elimination plus back substitution does not.)

    Args:
        A: ``(..., s, s)`` non-singular. B: ``(..., s, r)``.

    Returns:
        X ``(..., s, r)``.
    """
    s = A.shape[-1]
    M = jnp.concatenate([A, jnp.broadcast_to(B, A.shape[:-1] + B.shape[-1:])], axis=-1)
    rows = jnp.arange(s)
    for i in range(s):
        col = jnp.where(rows >= i, jnp.abs(M[..., :, i]), -1.0)
        p = jnp.argmax(col, axis=-1)  # (...,)
        row_i = M[..., i, :]
        row_p = jnp.take_along_axis(M, p[..., None, None], axis=-2)[..., 0, :]
        at_i = (rows == i).astype(M.dtype)[:, None]
        at_p = (rows == p[..., None]).astype(M.dtype)[..., :, None]
        M = M + at_i * (row_p - row_i)[..., None, :] + at_p * (row_i - row_p)[..., None, :]
        below = (rows > i).astype(M.dtype)[:, None]
        M = M - below * (M[..., :, i : i + 1] / M[..., i : i + 1, i : i + 1]) * M[..., i : i + 1, :]
    U, Y = M[..., :s], M[..., s:]
    X = jnp.zeros_like(Y)
    for i in range(s - 1, -1, -1):
        X = X.at[..., i, :].set((Y[..., i, :] - jnp.sum(U[..., i, :, None] * X, axis=-2)) / U[..., i, i, None])
    return X


def inverse(A):
    """Inverse of batches of small matrices ``(s, s, *batch)`` (`gauss_jordan`)."""
    return gauss_jordan(A, identity(A.shape[0], A.shape[2:], A.dtype))


def inverse2(A):
    """Inverse of batches of 2x2 matrices ``(2, 2, *batch)`` in closed form (adjugate / determinant)."""
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    det = a * d - b * c
    return jnp.stack([jnp.stack([d, -b]), jnp.stack([-c, a])]) / det


class Level(NamedTuple):
    """One level of block cyclic reduction on ``2h`` blocks (odd blocks eliminated).

    Attributes (each ``(h, s, s, *batch)``):
        Le, Ue: Couplings of the even blocks to their odd neighbours.
        DL, DU: ``Do^-1 Lo`` and ``Do^-1 Uo`` of the odd blocks.
        Dinv: ``Do^-1``.
    """

    Le: jnp.ndarray
    Ue: jnp.ndarray
    DL: jnp.ndarray
    DU: jnp.ndarray
    Dinv: jnp.ndarray


class CyclicFactor(NamedTuple):
    """Block cyclic reduction of a block-tridiagonal matrix, ready for any right-hand side.

    Attributes:
        levels: One `Level` per reduction, finest first (``ceil(log2 m)`` of them).
        last: Inverse of the single block left after the last level ``(s, s, *batch)``.

    The number of blocks of each level (and the padding of odd counts with a decoupled
    identity block) follows from the shapes of the right-hand side: nothing static is stored.
    """

    levels: tuple
    last: jnp.ndarray


def _pad(x, value=None):
    """Append one block (zeros, or ``value`` ``(1, ...)``) along the block axis."""
    return jnp.concatenate([x, jnp.zeros_like(x[:1]) if value is None else value], axis=0)


def _left(x):
    """The quantity of odd block 2i-1 seen from even block 2i (zero for i = 0)."""
    return jnp.concatenate([jnp.zeros_like(x[:1]), x[:-1]], axis=0)


def _next(x):
    """The quantity of even block 2i+2 seen from odd block 2i+1 (zero past the end)."""
    return jnp.concatenate([x[1:], jnp.zeros_like(x[:1])], axis=0)


def cyclic_factor(L, D, U, unroll: bool = False) -> CyclicFactor:
    """Factor ``L_j x_{j-1} + D_j x_j + U_j x_{j+1}`` for j = 0..m-1 (L_0 = U_{m-1} = 0).

    Args:
        L, D, U: ``(m, s, s, *batch)``. Block Gauss elimination without pivoting: the blocks
            must be diagonally dominant or positive-definite-like (rope matrices with the upper
            end fixed: mass plus stiffness, or either alone).
        unroll: Unrolled products (`mm`): faster, larger program.

    Returns:
        The `CyclicFactor`: ``ceil(log2 m)`` vectorised levels, O(m) work, no loop over
        blocks.
    """
    levels = []
    s = D.shape[1]
    while D.shape[0] > 1:
        if D.shape[0] % 2:  # pad with a decoupled identity block
            L, D, U = _pad(L), _pad(D, identity(s, D.shape[3:], D.dtype)[None]), _pad(U)
        Le, De, Ue = L[0::2], D[0::2], U[0::2]
        Lo, Do, Uo = L[1::2], D[1::2], U[1::2]
        eye = jnp.broadcast_to(identity(s, Do.shape[3:], D.dtype), Do.shape)
        Y = _gauss_jordan_blocks(Do, jnp.concatenate([Lo, Uo, eye], axis=2))
        DL, DU, Dinv = Y[:, :, :s], Y[:, :, s : 2 * s], Y[:, :, 2 * s :]
        levels.append(Level(Le, Ue, DL, DU, Dinv))
        L = -mm_blocks(Le, _left(DL), unroll)
        D = De - mm_blocks(Le, _left(DU), unroll) - mm_blocks(Ue, DL, unroll)
        U = -mm_blocks(Ue, DU, unroll)
        if unroll:
            L, D, U = materialize((L, D, U))
    return CyclicFactor(tuple(levels), inverse(D[0]))


def cyclic_solve(factor: CyclicFactor, B, unroll: bool = False):
    """Solve with a `cyclic_factor`: ``B`` ``(m, s, r, *batch)`` -> X of the same shape.

    The factor's batch axes broadcast against ``B``'s (one factor, many right-hand sides).
    ``unroll``: see `mm`.
    """
    return _apply(factor.levels, factor.last, B, unroll)


def _apply(levels, last, B, unroll):
    m = B.shape[0]
    if not levels:
        return mm(last, B[0], unroll)[None]
    if m % 2:
        return _apply(levels, last, _pad(B), unroll)[:m]
    lv = levels[0]
    Be, Bo = B[0::2], B[1::2]
    DB = mm_blocks(lv.Dinv, Bo, unroll)
    Bn = Be - mm_blocks(lv.Le, _left(DB), unroll) - mm_blocks(lv.Ue, DB, unroll)
    if unroll:
        DB, Bn = materialize((DB, Bn))
    Xe = _apply(levels[1:], last, Bn, unroll)
    Xo = DB - mm_blocks(lv.DL, Xe, unroll) - mm_blocks(lv.DU, _next(Xe), unroll)
    return jnp.stack([Xe, Xo], axis=1).reshape((2 * Xe.shape[0],) + Xe.shape[1:])


def block_tridiagonal_solve(L, D, U, B):
    """Solve L_j x_{j-1} + D_j x_j + U_j x_{j+1} = B_j for j = 0..m-1 (L_0 = U_{m-1} = 0).

    Usual layout: L, D, U ``(..., m, s, s)``, B ``(..., m, s, r)``; returns X ``(..., m, s, r)``
    (factor and solve in one call; the work runs entries major).
    """

    def em(x):  # (..., m, s, r) -> (m, s, r, ...)
        return jnp.moveaxis(x, (-3, -2, -1), (0, 1, 2))

    X = cyclic_solve(cyclic_factor(em(L), em(D), em(U)), em(B))
    return jnp.moveaxis(X, (0, 1, 2), (-3, -2, -1))
