"""Small-block linear algebra without LAPACK: block-tridiagonal cyclic reduction, split into a
factorisation and its application, and small dense solves by Gauss-Jordan.

Everything here is elementwise, vectorised ``jnp`` math on batches of small blocks. It never
calls a LAPACK custom call: under ``vmap`` inside ``lax.scan`` a batched LAPACK LU (``getrf``)
can wait for XLA's intra-op thread pool from inside that pool and hang forever. The
factorisation depends on the matrix only, so under ``vmap`` it stays unbatched whenever the
matrix is (designs that share parameters), and one factorisation serves any number of
right-hand sides.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


def mm(a, b):
    """Batched small matrix product ``(..., p, q) @ (..., q, r)`` as a fused multiply-reduce.

    Broadcasts leading axes; elementwise math vectorises across them (no dot kernel per block).
    """
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def gauss_jordan(A, B):
    """Solve ``A X = B`` for batches of small matrices by Gauss-Jordan elimination, no pivoting.

    Args:
        A: ``(..., s, s)``; every leading principal minor must be safely non-zero (diagonally
            dominant or positive-definite-like blocks: rope blocks, Schur complements with a
            mass on the diagonal).
        B: ``(..., s, r)``.

    Returns:
        X ``(..., s, r)``: ``s`` steps of vectorised elementwise work.
    """
    s = A.shape[-1]
    M = jnp.concatenate([A, jnp.broadcast_to(B, A.shape[:-1] + B.shape[-1:])], axis=-1)
    for i in range(s):
        pivot = M[..., i:i + 1, :] / M[..., i:i + 1, i:i + 1]
        unit = (jnp.arange(s) == i).astype(M.dtype)[:, None]
        M = M - (M[..., :, i:i + 1] - unit) * pivot
    return M[..., s:]


def inverse(A):
    """Inverse of batches of small matrices ``(..., s, s)`` (:func:`gauss_jordan`, no pivoting)."""
    s = A.shape[-1]
    return gauss_jordan(A, jnp.broadcast_to(jnp.eye(s, dtype=A.dtype), A.shape))


def inverse2(A):
    """Inverse of batches of 2x2 matrices ``(..., 2, 2)`` in closed form (adjugate / determinant)."""
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    det = a * d - b * c
    return jnp.stack([jnp.stack([d, -b], -1), jnp.stack([-c, a], -1)], -2) / det[..., None, None]


class Level(NamedTuple):
    """One level of block cyclic reduction on ``2h`` blocks (odd blocks eliminated).

    Attributes:
        Le, Ue: Couplings of the even blocks to their odd neighbours ``(..., h, s, s)``.
        DL, DU: ``Do^-1 Lo`` and ``Do^-1 Uo`` of the odd blocks ``(..., h, s, s)``.
        Dinv: ``Do^-1`` ``(..., h, s, s)``.
    """

    Le: jnp.ndarray
    Ue: jnp.ndarray
    DL: jnp.ndarray
    DU: jnp.ndarray
    Dinv: jnp.ndarray


class CyclicFactor(NamedTuple):
    """Block cyclic reduction of a block-tridiagonal matrix, ready for any right-hand side.

    Attributes:
        levels: One :class:`Level` per reduction, finest first (``ceil(log2 m)`` of them).
        last: Inverse of the single block left after the last level ``(..., s, s)``.

    The number of blocks of each level (and the padding of odd counts with a decoupled
    identity block) follows from the shapes of the right-hand side: nothing static is stored.
    """

    levels: tuple
    last: jnp.ndarray


def _pad(x):
    return jnp.concatenate([x, jnp.zeros_like(x[..., :1, :, :])], axis=-3)


def _left(x):
    """The quantity of odd block 2i-1 seen from even block 2i (zero for i = 0)."""
    return jnp.concatenate([jnp.zeros_like(x[..., :1, :, :]), x[..., :-1, :, :]], axis=-3)


def _next(x):
    """The quantity of even block 2i+2 seen from odd block 2i+1 (zero past the end)."""
    return jnp.concatenate([x[..., 1:, :, :], jnp.zeros_like(x[..., :1, :, :])], axis=-3)


def cyclic_factor(L, D, U) -> CyclicFactor:
    """Factor ``L_j x_{j-1} + D_j x_j + U_j x_{j+1}`` for j = 0..m-1 (L_0 = U_{m-1} = 0).

    Args:
        L, D, U: ``(..., m, s, s)``. Block Gauss elimination without pivoting: the blocks must
            be diagonally dominant or positive-definite-like (rope matrices with the upper end
            fixed: mass plus stiffness, or either alone).

    Returns:
        The :class:`CyclicFactor`: ``ceil(log2 m)`` vectorised levels, O(m) work, no loop over
        blocks.
    """
    levels = []
    while D.shape[-3] > 1:
        if D.shape[-3] % 2:  # pad with a decoupled identity block
            s = D.shape[-1]
            eye = jnp.broadcast_to(jnp.eye(s, dtype=D.dtype), D[..., :1, :, :].shape)
            L, D, U = _pad(L), jnp.concatenate([D, eye], axis=-3), _pad(U)
        Le, De, Ue = (x[..., 0::2, :, :] for x in (L, D, U))
        Lo, Do, Uo = (x[..., 1::2, :, :] for x in (L, D, U))
        s = D.shape[-1]
        Y = gauss_jordan(Do, jnp.concatenate([Lo, Uo, jnp.broadcast_to(jnp.eye(s, dtype=D.dtype), Do.shape)], -1))
        DL, DU, Dinv = Y[..., :s], Y[..., s:2 * s], Y[..., 2 * s:]
        levels.append(Level(Le, Ue, DL, DU, Dinv))
        L, D, U = -mm(Le, _left(DL)), De - mm(Le, _left(DU)) - mm(Ue, DL), -mm(Ue, DU)
    return CyclicFactor(tuple(levels), inverse(D[..., 0, :, :]))


def cyclic_solve(factor: CyclicFactor, B):
    """Solve with a :func:`cyclic_factor`: ``B`` ``(..., m, s, r)`` -> X ``(..., m, s, r)``.

    The factor's leading axes broadcast against ``B``'s (one factor, many right-hand sides).
    """
    return _apply(factor.levels, factor.last, B)


def _apply(levels, last, B):
    m = B.shape[-3]
    if not levels:
        return mm(last[..., None, :, :], B)
    if m % 2:
        return _apply(levels, last, _pad(B))[..., :m, :, :]
    lv = levels[0]
    Be, Bo = B[..., 0::2, :, :], B[..., 1::2, :, :]
    DB = mm(lv.Dinv, Bo)
    Xe = _apply(levels[1:], last, Be - mm(lv.Le, _left(DB)) - mm(lv.Ue, DB))
    Xo = DB - mm(lv.DL, Xe) - mm(lv.DU, _next(Xe))
    return jnp.stack([Xe, Xo], axis=-3).reshape(Xe.shape[:-3] + (2 * Xe.shape[-3],) + Xe.shape[-2:])


def block_tridiagonal_solve(L, D, U, B):
    """Solve L_j x_{j-1} + D_j x_j + U_j x_{j+1} = B_j for j = 0..m-1 (L_0 = U_{m-1} = 0).

    L, D, U ``(..., m, s, s)``, B ``(..., m, s, r)``; returns X ``(..., m, s, r)``: factor
    (:func:`cyclic_factor`) and solve (:func:`cyclic_solve`) in one call.
    """
    return cyclic_solve(cyclic_factor(L, D, U), B)
