"""Block Thomas algorithm: block-tridiagonal LU for short chains of 4x4 blocks, no LAPACK.

The rope matrices of `jaxhoist.kkt` are block tridiagonal with one 4x4 block per element
(node-major (u, theta) pairs). For the few elements of a typical run (n = 5) the sequential
block elimination

    S_0 = D_0,   S_j = D_j - L_j S_{j-1}^-1 U_{j-1}          (j = 1 .. n-1)

does about a third of the work of cyclic reduction (`jaxhoist.tridiagonal.cyclic_factor`,
which pays for its log2(n) depth with extra products and padding; XLA's count at n = 5:
8.8 against 31 kflop per rope). Measured on the 2-core CPU (factor of 10 step matrices of 2 ropes; of 64 designs x
10 x 2): n = 5 blocks 3.5x (5.7x) faster than cyclic reduction, n = 10 1.2x (3.1x).
Cyclic reduction stays the choice for long ropes, where the n sequential steps of this
elimination become n kernels.

The factorisation comes in two forms of the same arithmetic: a `jax.lax.scan` over the
pivots (one copy of a pivot in the program; the default) and the pivots written out
(``unroll``), for the plans of parameter sweeps only (`jaxhoist.frames.unrolled_factor`).
Written out everywhere, with unrolled products, the factorisations and solves of the initial
state and of the restarts alone made up a third of a run's program; with the loops one run
compiled in 10 s instead of 15, a 256-design deviation sweep in 12 s instead of 17, at the
same speed (measured side by side, 2-core CPU). The solves (`thomas_solve`) are written out
everywhere, with compact products: a handful of kernels per block, no loop.

Layout "entries major" as in `jaxhoist.tridiagonal`: blocks ``(m, 4, 4, *batch)`` with
every batch axis (ropes, time steps, designs) minor, so each elementwise operation runs over
long contiguous rows. The 4x4 inverses are written out in 2x2 blocks (closed form), no
pivoting: the blocks must be diagonally dominant or positive-definite-like (rope matrices
with the upper end fixed: mass plus stiffness, or either alone), whose leading 2x2 blocks and
Schur complements are then safely non-singular.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .tridiagonal import materialize, mm

#: Longest chain (blocks = elements per rope) factored by this algorithm in `jaxhoist.kkt`;
#: longer ones use cyclic reduction. Measured (2-core CPU): the block Thomas solve is faster
#: up to ~12 blocks (its unrolled program grows linearly with the chain).
THOMAS_MAX = 12


class ThomasFactor(NamedTuple):
    """Block LU of a block-tridiagonal matrix, ready for any right-hand side.

    Attributes (each ``(m, 4, 4, *batch)``):
        Sinv: Inverses of the pivots S_j.
        W: ``S_j^-1 U_j`` (zero for the last block).
        L: The sub-diagonal blocks L_j (L_0 = 0), for the forward sweep.
    """

    Sinv: jnp.ndarray
    W: jnp.ndarray
    L: jnp.ndarray


def _inverse2(a, b, c, d):
    """Entries of the inverse of [[a, b], [c, d]] (arrays of one shape)."""
    det = a * d - b * c
    return d / det, -b / det, -c / det, a / det


def _mul2(x, y):
    """Product of two 2x2 matrices given as entry tuples (a, b, c, d), row major."""
    return (
        x[0] * y[0] + x[1] * y[2],
        x[0] * y[1] + x[1] * y[3],
        x[2] * y[0] + x[3] * y[2],
        x[2] * y[1] + x[3] * y[3],
    )


def inverse4(S):
    """Inverses of 4x4 matrices ``(4, 4, *batch)`` by 2x2 blocks, no pivoting.

    With S = [[A, B], [C, D]] (2x2 blocks) and the Schur complement T = D - C A^-1 B:
    S^-1 = [[A^-1 + A^-1 B T^-1 C A^-1, -A^-1 B T^-1], [-T^-1 C A^-1, T^-1]]. About 150 flops
    per matrix, against ~400 for Gauss-Jordan on [S | I].
    """

    def block(r, c):
        return S[r, c], S[r, c + 1], S[r + 1, c], S[r + 1, c + 1]

    Ai = _inverse2(*block(0, 0))
    AiB = _mul2(Ai, block(0, 2))
    CAi = _mul2(block(2, 0), Ai)
    Ti = _inverse2(*(d - e for d, e in zip(block(2, 2), _mul2(block(2, 0), AiB), strict=True)))
    TR = _mul2(AiB, Ti)
    BL = _mul2(Ti, CAi)
    TL = tuple(a + e for a, e in zip(Ai, _mul2(TR, CAi), strict=True))
    rows = (
        (TL[0], TL[1], -TR[0], -TR[1]),
        (TL[2], TL[3], -TR[2], -TR[3]),
        (-BL[0], -BL[1], Ti[0], Ti[1]),
        (-BL[2], -BL[3], Ti[2], Ti[3]),
    )
    return jnp.stack([jnp.stack(r) for r in rows])


def thomas_factor(L, D, U, unroll: bool = False) -> ThomasFactor:
    """Factor ``L_j x_{j-1} + D_j x_j + U_j x_{j+1}`` for j = 0..m-1 (L_0 = U_{m-1} = 0).

    Args:
        L, D, U: ``(m, 4, 4, *batch)``, entries major.
        unroll: The m pivots written out (compact block products): about m times the
            program; it pays only where each design owns its factor (the step plans of
            parameter sweeps, `jaxhoist.frames.unrolled_factor`). False: one
            `jax.lax.scan` over the pivots (one copy of a pivot in the program; everywhere
            else, at the same speed).

    Returns:
        The `ThomasFactor`: m sequential pivots, each vectorised over the batch axes.
    """
    if not unroll:

        def pivot(W_prev, blocks):
            Lj, Dj, Uj = blocks
            Si = inverse4(Dj - mm(Lj, W_prev))  # L_0 = 0: S_0 = D_0 exactly
            Wj = mm(Si, Uj)
            return Wj, (Si, Wj)

        _, (Sinv_all, W_all) = jax.lax.scan(pivot, jnp.zeros_like(U[0]), (L, D, U))
        return ThomasFactor(Sinv_all, W_all, L)
    Sinv: list[jnp.ndarray] = []
    W: list[jnp.ndarray] = []
    for j in range(D.shape[0]):
        # Compact products: the unrolled ones (`mm` ``unroll``) were as fast here (0.98-0.99x)
        # and compiled 0.3-1.1 s longer (64-design parameter sweep, two runs side by side).
        S = D[j] if j == 0 else D[j] - mm(L[j], W[-1])
        Si = inverse4(S)
        # Stored once: XLA would otherwise recompute each pivot inside every later one.
        Si, Wj = materialize((Si, mm(Si, U[j])))
        Sinv.append(Si)
        W.append(Wj)
    return ThomasFactor(jnp.stack(Sinv), jnp.stack(W), L)


def thomas_end_response(factor: ThomasFactor, unroll: bool = False):
    """The solution for unit loads on the last two unknowns: ``(m, 4, 2, *batch)``.

    Column c is ``T^-1 e_c`` with e_c the unit vector of entry 2 + c of the last block (a
    rope's lower-end u and theta). Its forward sweep is zero up to the last block, so only
    the back substitution remains: ``x_{m-1} = S_{m-1}^-1[:, 2:]``, ``x_j = -W_j x_{j+1}``;
    `thomas_solve` of those unit loads gives the same numbers for about twice the work.
    """
    m = factor.Sinv.shape[0]
    if not unroll:

        def back(x_next, Wj):
            x = -mm(Wj, x_next)
            return x, x

        last = factor.Sinv[m - 1][:, 2:]
        rest = jax.lax.scan(back, last, factor.W[:-1], reverse=True)[1]
        return jnp.concatenate([rest, last[None]])
    x = [factor.Sinv[m - 1][:, 2:]]
    for j in range(m - 2, -1, -1):
        x.append(-mm(factor.W[j], x[-1]))
    return jnp.stack(x[::-1])


def thomas_solve(factor: ThomasFactor, B):
    """Solve with a `thomas_factor` (either form): ``B`` ``(m, 4, r, *batch)`` -> X of the same shape.

    The factor's batch axes broadcast against ``B``'s (one factor, many right-hand sides).
    Forward and back substitution, each written out block by block with compact products.
    """
    batch = jnp.broadcast_shapes(factor.L.shape[3:], B.shape[3:])
    zero = jnp.zeros(B.shape[1:3] + batch, B.dtype)

    def forward(y_prev, blocks):  # y_j = S_j^-1 (b_j - L_j y_{j-1}), L_0 = 0
        Lj, Sj, Bj = blocks
        y = mm(Sj, Bj - mm(Lj, y_prev))
        return y, y

    def back(x_next, blocks):  # x_j = y_j - W_j x_{j+1}, W_{m-1} = 0
        Wj, yj = blocks
        x = yj - mm(Wj, x_next)
        return x, x

    # Both sweeps unrolled by the scan: a loop's per-block bookkeeping (counter, copies,
    # stacking of the outputs) was 21 of ~126 kernels of a step. One design and 64-design
    # parameter sweeps stepped 1.04-1.07x faster, deviation sweeps the same, compile time the
    # same (three runs side by side, 2-core CPU); unrolled products (`mm` ``unroll``) were
    # no faster and compile longer.
    _, y_all = jax.lax.scan(forward, zero, (factor.L, factor.Sinv, B), unroll=True)
    return jax.lax.scan(back, zero, (factor.W, y_all), reverse=True, unroll=True)[1]
