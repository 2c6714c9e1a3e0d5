"""Saddle-point (KKT) solves of the constrained system: dense reference and structured.

The blended system is ``A x - G^T lam = rhs``, ``w (G x - b) + (1 - w) c lam = 0`` with the
rows of `jaxhoist.constraints.ConstraintRows`. The structured solve exploits that ropes
are coupled to each other and to the "small" DOFs (the conveyance's 3, and an equaliser's k
pistons after them) only through the
constraints. It is split in two:

- `factor` depends on the matrix ``A`` only (parameters, l, v, a, dt): the per-rope
  block-tridiagonal elimination and the ropes' lower-end response to unit end forces. Under
  ``vmap`` over designs that share parameters (drive-deviation sweeps) it stays unbatched:
  one factorisation per step serves the whole batch.
- `solve_factored` applies it to one right-hand side and solves the small Schur system
  on the small DOFs, where the row weights (the slack mask) and any extra rows on the small
  DOFs enter.

Neither calls LAPACK (see `jaxhoist.tridiagonal`: a batched LU inside the time loop can
deadlock XLA's CPU thread pool); the dense ``(D, D)`` path of `solve_kkt` is the pivoted
LU reference, for tests and one-off solves outside the time loop.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .assembly import Blocks
from .constraints import ConstraintRows
from .thomas import THOMAS_MAX, ThomasFactor, thomas_end_response, thomas_factor, thomas_solve
from .tridiagonal import (
    CyclicFactor,
    block_tridiagonal_solve,
    cyclic_factor,
    cyclic_solve,
    gauss_jordan,
    solve_pivoted,
    unrolled_sum,
)

__all__ = [
    "DENSE_ROPE_MAX",
    "KKTFactor",
    "block_tridiagonal_solve",
    "factor",
    "project",
    "rope_tridiagonal",
    "solve_factored",
    "solve_kkt",
]

#: Up to this many elements per rope, `factor` also forms the explicit inverse of each
#: reduced rope matrix ``(4n, 4n)``: a solve is then one small matrix product (one kernel, a
#: GEMM across designs under ``vmap``) instead of ~log2(n) levels of back-substitution. Its
#: O(n^2) cost stays below the levels' up to about this size (measured, benchmarks/RESULTS.md).
DENSE_ROPE_MAX = 8


class KKTFactor(NamedTuple):
    """Factorisation of a block-diagonal ``A`` (`jaxhoist.assembly.Blocks`) for
    `solve_factored`; independent of right-hand sides, row weights and row targets.

    Every field may carry the same leading batch axes (one factor per time step of a plan):
    `factor` of stacked matrices; slice them off before `solve_factored`.

    Attributes:
        rope: Factor of the reduced rope matrices (the rope without its prescribed upper
            node, 4x4 blocks of node-major (u, theta) pairs): block Thomas
            (`jaxhoist.thomas`, n <= ``THOMAS_MAX``) or cyclic reduction
            (`jaxhoist.tridiagonal`), arrays ``(..., 4, 4, k)`` entries major, or None
            when ``inverse`` is used.
        inverse: Explicit inverses of the reduced rope matrices ``(k, 4n, 4n)`` (n <=
            `DENSE_ROPE_MAX`), or None.
        Z: Response of the free rope DOFs to unit forces on (u_{i,2n}, theta_{i,2n})
            ``(k, n, 4, 2)`` [m/N, rad/(N m)].
        T0: Columns of the upper node in the rope's first block ``(k, 4, 2)``.
        R0: Rows of the upper node over element 0's nodes ``(k, 2, 6)`` (node-major).
        small: The block of the small DOFs ``(m, m)`` (conveyance: m = 3; 3 + k with an
            equaliser's pistons).
    """

    rope: CyclicFactor | ThomasFactor | None
    inverse: jnp.ndarray | None
    Z: jnp.ndarray
    T0: jnp.ndarray
    R0: jnp.ndarray
    small: jnp.ndarray


def solve_kkt(A, rhs_dyn, rows: ConstraintRows, refine: int = 0):
    """Solve the blended saddle-point system.

    ``A x - G^T lam = rhs_dyn`` and ``w (G x - b) + (1 - w) c lam = 0``.

    Args:
        A: ``Blocks`` (structured: `factor` then `solve_factored`), a
            `KKTFactor` (structured, factorisation reused), or a dense ``(D, D)``
            matrix (one dense LU with partial pivoting: the reference implementation).
        rhs_dyn: ``(D,)``.
        rows: The constraint rows (G, b, weights, compliance), ``(4k + e)`` of them: the 4k
            rope rows of `jaxhoist.constraints`, then ``e`` >= 0 extra rows that touch
            only the small DOFs (structured path; the dense path takes any rows).
        refine: Steps of iterative refinement (``Blocks`` only): the unpivoted elimination
            of K alone (the static start, whose rope blocks mix N/m and N m/rad scales) leaves
            a ~1e-10 relative residual; one step brings it to round-off.

    Returns:
        ``(x, lam)``: ``(D,)`` and ``(4k + e,)``.
    """
    if isinstance(A, Blocks):
        fac = factor(A)
        x, lam = solve_factored(fac, rhs_dyn, rows)
        for _ in range(refine):
            w, c = rows.weights, rows.compliance
            # The residual's row part, as a target: w (G dx - b') + (1 - w) c dlam = 0.
            row_res = jnp.where(w > 0, rows.b - rows.G @ x - (1.0 - w) * c * lam / jnp.where(w > 0, w, 1.0), 0.0)
            dx, dlam = solve_factored(fac, rhs_dyn + rows.G.T @ lam - A @ x, rows._replace(b=row_res))
            x, lam = x + dx, lam + dlam
        return x, lam
    if isinstance(A, KKTFactor):
        return solve_factored(A, rhs_dyn, rows)
    G, w = rows.G, rows.weights
    D = A.shape[0]
    top = jnp.concatenate([A, -G.T], axis=1)
    bottom = jnp.concatenate([w[:, None] * G, jnp.diag((1.0 - w) * rows.compliance)], axis=1)
    sol = jnp.linalg.solve(jnp.concatenate([top, bottom], axis=0), jnp.concatenate([rhs_dyn, w * rows.b]))
    return sol[:D], sol[D:]


def factor(A: Blocks, dense: bool = False, unroll: bool = False) -> KKTFactor:
    """Factor a block-diagonal matrix for `solve_factored` (no LAPACK).

    Per rope: the upper-end rows fix u_{i,0} and theta_{i,0}, so those DOFs are eliminated;
    the reduced rope matrix is block tridiagonal in 4x4 blocks (nodes 2j+1, 2j+2 of element
    j) and is factored by the block Thomas algorithm (n <= `jaxhoist.thomas.THOMAS_MAX`) or
    block cyclic reduction (O(n) work in ~log2(n) levels), and, with
    ``dense`` and n <= `DENSE_ROPE_MAX`, inverted explicitly; then the response to unit forces at the two
    lower-end DOFs (u_{i,2n}, theta_{i,2n}). All ropes and leading batch axes form one flat,
    minor batch axis of the elimination (vectorised across them).

    Args:
        A: ``ropes`` ``(..., k, n, 6, 6)`` element matrices, ``conv`` ``(..., m, m)`` small block;
            ``...``: optional leading batch axes (e.g. the time steps of a plan).
        dense: Also form the explicit inverses (about 1.5x the factorisation's cost): worth it
            when one factor serves many right-hand sides (designs sharing parameters), where a
            solve becomes one GEMM across designs.
        unroll: The block elimination written out (`jaxhoist.thomas.thomas_factor`; for
            long ropes cyclic reduction with unrolled products, `jaxhoist.tridiagonal.mm`):
            a larger program, faster where the batch is wide and owns its factors (a
            parameter sweep's plans, `jaxhoist.frames.unrolled_factor`); False: the block
            Thomas pivots in a loop, the smallest program.

    Returns:
        The `KKTFactor` (with the same leading axes). Depends on ``A`` only: shared by
        every right-hand side.
    """
    lead = A.ropes.shape[:-4]
    k, n = A.ropes.shape[-4:-2]
    L, D, U, T0, R0 = _rope_blocks(A.ropes.reshape((-1, n, 6, 6)))  # entries major, batch (F,) = (... k)
    # Short ropes: sequential block elimination (a third of cyclic reduction's work); long
    # ones: cyclic reduction (log2(n) depth, fewer kernels). See jaxhoist.thomas.
    thomas = n <= THOMAS_MAX
    cf = thomas_factor(L, D, U, unroll) if thomas else cyclic_factor(L, D, U, unroll)
    F = D.shape[-1]

    def normal(x, block_axes):  # (entries..., F) -> (..., k, entries...)
        return jnp.moveaxis(x, -1, 0).reshape(lead + (k,) + x.shape[:block_axes])

    T0, R0 = normal(T0, 2), normal(R0, 2)
    if dense and n <= DENSE_ROPE_MAX:
        eye = jnp.broadcast_to(jnp.eye(4 * n, dtype=D.dtype).reshape(n, 4, 4 * n, 1), (n, 4, 4 * n, F))
        inv = normal(_apply(cf, eye, unroll).reshape(4 * n, 4 * n, F), 2)  # (..., k, 4n, 4n)
        Z = inv[..., 4 * n - 2 :].reshape(inv.shape[:-2] + (n, 4, 2))
        return KKTFactor(None, inv, Z, T0, R0, A.conv)
    if isinstance(cf, ThomasFactor):  # the back substitution alone (the unit loads' forward sweep is zero)
        Z = normal(thomas_end_response(cf, unroll), 3)
    else:
        unit = jnp.zeros((n, 4, 2, F), D.dtype).at[n - 1, 2:].set(jnp.eye(2)[:, :, None])
        Z = normal(_apply(cf, unit, unroll), 3)

    def stored(x):  # (entries..., F) -> (..., entries..., k): leading axes in front (sliceable), ropes minor
        x = x.reshape(x.shape[:-1] + lead + (k,))
        return jnp.moveaxis(x, tuple(range(x.ndim - 1 - len(lead), x.ndim - 1)), tuple(range(len(lead))))

    return KKTFactor(jax.tree_util.tree_map(stored, cf), None, Z, T0, R0, A.conv)


def _apply(cf: CyclicFactor | ThomasFactor, B, unroll: bool = False):
    """Apply either rope factor to ``B`` ``(m, 4, r, *batch)`` (entries major)."""
    if isinstance(cf, ThomasFactor):
        return thomas_solve(cf, B)
    return cyclic_solve(cf, B, unroll)


def _rope_solve(fac: KKTFactor, b):
    """Reduced rope solve for right-hand sides ``b`` ``(k, n, 4)``."""
    k, n = b.shape[:2]
    if fac.inverse is not None:
        # One small GEMV per rope; a GEMM across designs under vmap (the factor is shared).
        return jnp.einsum("kij,kj->ki", fac.inverse, b.reshape(k, 4 * n)).reshape(k, n, 4)
    assert fac.rope is not None  # a factor holds either the inverse or the rope factor
    x = _apply(fac.rope, jnp.moveaxis(b, 0, -1)[:, :, None])  # (n, 4, 1, k)
    return jnp.moveaxis(x[:, :, 0], -1, 0)


def _inverse2(A):
    """Inverses of 2x2 matrices ``(..., 2, 2)`` (adjugate over determinant)."""
    a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
    adj = jnp.stack([jnp.stack([d, -b], -1), jnp.stack([-c, a], -1)], -2)
    return adj / (a * d - b * c)[..., None, None]


def solve_factored(fac: KKTFactor, rhs_dyn, rows: ConstraintRows):
    """Structured solve of the blended saddle-point system with a `factor` of ``A``.

    1. eliminate the prescribed upper ends (upper-end rows must have weight 1) and solve the
       reduced rope systems for the load (one application of the factor);
    2. eliminate each rope's two attachment/torsion multipliers (2x2 blocks, closed form):
       ``mu_i = (W_i S_i + (1 - W_i) C_i)^-1 W_i (r_i - y_i - H_i x_s)``, S_i the lower-end
       response, H_i the rows' small-DOF columns (read from G);
    3. solve the small Schur system on the small DOFs x_s by Gauss-Jordan: with a mass (or the
       ropes' end stiffness) on the small diagonal its leading minors are safely non-zero.
       Bordered by extra rows (beyond 4k, touching only small DOFs: an equaliser's volume and
       stop rows) it is solved by elimination with partial pivoting instead: its Schur block
       alone may be singular (pistons without stiffness in a static solve), the bordered
       system is not;
    4. back-substitute; the upper-end reactions follow from the eliminated rows.

    Args:
        fac: `factor` of A (no leading batch axes).
        rhs_dyn: ``(D,)`` with D = k 2N + m.
        rows: ``4k + e`` rows (see `solve_kkt`).

    Returns:
        ``(x, lam)``: ``(D,)`` and ``(4k + e,)``.
    """
    k, n = fac.Z.shape[:2]
    N = 2 * n + 1
    P = 2 * N
    m = fac.small.shape[-1]
    G, w, c, r = rows.G, rows.weights, rows.compliance, rows.b
    rr = rhs_dyn[: k * P].reshape(k, P)
    rc = rhs_dyn[k * P :]
    xt = jnp.stack([r[:k], r[k : 2 * k]], axis=1)  # prescribed top values (u, theta), (k, 2)
    nodal = jnp.stack([rr[:, :N], rr[:, N:]], axis=-1)  # (k, N, 2): node-major (u, theta)
    b = nodal[:, 1:].reshape(k, n, 4)
    b = b.at[:, 0].add(-unrolled_sum(fac.T0 * xt[:, None, :], -1))  # the top node's columns, moved right
    y = _rope_solve(fac, b)  # (k, n, 4)
    bnd = y[:, n - 1, 2:]  # (k, 2) lower-end values under the load alone
    S = fac.Z[:, n - 1, 2:, :]  # (k, 2, 2) lower-end response to unit end forces
    # Coupling rows of rope i on the small DOFs: rows (2k + i, 3k + i) of G.
    H = jnp.stack([G[2 * k : 3 * k, k * P :], G[3 * k : 4 * k, k * P :]], axis=1)  # (k, 2, m)
    wi, ci, ri = (jnp.stack([x[2 * k : 3 * k], x[3 * k : 4 * k]], axis=1) for x in (w, c, r))
    blend = wi[:, :, None] * S + jnp.eye(2) * ((1.0 - wi) * ci)[:, :, None]  # (k, 2, 2)
    Pw = _inverse2(blend) * wi[:, None, :]  # blend^-1 W
    # Small contractions as adds (`jaxhoist.tridiagonal.unrolled_sum`: no library call per step).
    PH = unrolled_sum(Pw[:, :, :, None] * H[:, None, :, :], 2)  # (k, 2, m)
    Pg = unrolled_sum(Pw * (ri - bnd)[:, None, :], 2)  # (k, 2)
    schur = fac.small + unrolled_sum(H[:, :, :, None] * PH[:, :, None, :], (0, 1))  # (m, m)
    rhs_s = rc + unrolled_sum(H * Pg[:, :, None], (0, 1))
    e = G.shape[0] - 4 * k
    if e:
        Ge, we, ce, be = G[4 * k :, k * P :], w[4 * k :], c[4 * k :], r[4 * k :]
        top = jnp.concatenate([schur, -Ge.T], axis=1)
        bottom = jnp.concatenate([we[:, None] * Ge, jnp.diag((1.0 - we) * ce)], axis=1)
        bordered = jnp.concatenate([top, bottom], axis=0)
        # Equilibrate each border row and column to the Schur block's scale, so that partial
        # pivoting compares like with like (the solution does not depend on the scaling).
        scale = jax.lax.stop_gradient(jnp.max(jnp.abs(schur)) / jnp.maximum(jnp.max(jnp.abs(Ge), axis=1), 1e-300))
        d = jnp.concatenate([jnp.ones(m), scale])
        rhs_b = jnp.concatenate([rhs_s, we * be]) * d
        z = solve_pivoted(bordered * d[:, None] * d[None, :], rhs_b[:, None])[:, 0] * d
        xs, lam_extra = z[:m], z[m:]
    else:
        xs, lam_extra = gauss_jordan(schur, rhs_s[:, None])[:, 0], jnp.zeros((0,), rhs_dyn.dtype)
    mu = Pg - unrolled_sum(PH * xs, 2)  # (k, 2)
    xf = (y + unrolled_sum(fac.Z * mu[:, None, None, :], 3)).reshape(k, 2 * n, 2)
    nodes = jnp.concatenate([xt[:, None, :], xf], axis=1)  # (k, N, 2)
    xr = jnp.concatenate([nodes[..., 0], nodes[..., 1]], axis=1)
    # Reactions: the top node's rows of element 0 times its nodes, minus the load there.
    lam_top = unrolled_sum(fac.R0 * nodes[:, None, :3].reshape(k, 1, 6), 2) - nodal[:, 0]  # (k, 2)
    lam = jnp.concatenate([lam_top[:, 0], lam_top[:, 1], mu[:, 0], mu[:, 1], lam_extra])
    return jnp.concatenate([xr.reshape(-1), xs]), lam


def _rope_blocks(E):
    """`rope_tridiagonal` entries major: ``E`` ``(..., n, 6, 6)`` -> L, D, U
    ``(n, 4, 4, ...)``, T0 ``(4, 2, ...)``, R0 ``(2, 6, ...)`` (the batch axes minor)."""
    n = E.shape[-3]
    batch = E.shape[:-3]
    # Rows and columns (dof, node) -> (node, dof): node-major, the batch axes minor, in one
    # transpose (no static gather: in a profile of a 64-design parameter sweep the gather was
    # a kernel of its own, 0.5 ms per plan of 10 steps).
    nb = len(batch)
    e = jnp.transpose(E.reshape(batch + (n, 2, 3, 2, 3)), (nb, nb + 2, nb + 1, nb + 4, nb + 3, *range(nb)))
    keep = ((0, 0),) * nb  # no padding of the batch axes
    own = e[:, 1:, :, 1:, :].reshape((n, 4, 4) + batch)
    # Element j >= 1 also contributes its first node (2j, the second node of block j-1).
    corner = jnp.pad(e[1:, 0, :, 0, :], ((0, 1), (2, 0), (2, 0)) + keep)
    upper = jnp.pad(e[1:, 0, :, 1:, :].reshape((n - 1, 2, 4) + batch), ((0, 1), (2, 0), (0, 0)) + keep)
    lower = jnp.pad(e[1:, 1:, :, 0, :].reshape((n - 1, 4, 2) + batch), ((1, 0), (0, 0), (2, 0)) + keep)
    T0 = e[0, 1:, :, 0, :].reshape((4, 2) + batch)
    R0 = e[0, 0, :, :, :].reshape((2, 6) + batch)
    return lower, own + corner, upper, T0, R0


def rope_tridiagonal(E):
    """Block-tridiagonal form of ropes given by element matrices ``E`` ``(k, n, 6, 6)``.

    Unknown block j (0-based) holds the node-major DOFs (u, theta) of nodes 2j+1, 2j+2; node 0
    (the prescribed upper end) is left out. Returns L, D, U ``(k, n, 4, 4)`` (row block j with
    column blocks j-1, j, j+1; L_0 = U_{n-1} = 0), T0 ``(k, 4, 2)`` (block 0 on node 0) and
    R0 ``(k, 2, 6)`` (node 0's rows over element 0's nodes, node-major). Static slices only.
    """
    L, D, U, T0, R0 = _rope_blocks(E)
    blocks = [jnp.moveaxis(x, (0, 1, 2), (-3, -2, -1)) for x in (L, D, U)]
    return (*blocks, jnp.moveaxis(T0, (0, 1), (-2, -1)), jnp.moveaxis(R0, (0, 1), (-2, -1)))


def project(M, G, weights, x, target):
    """Mass-metric projection of ``x`` onto the active rows ``G x = target`` (weights 0/1).

    ``x+ = x - M^-1 G_a^T (G_a M^-1 G_a^T)^-1 (G_a x - target)``: the plastic impact law
    (docs/model.md, "Slack ropes") applied to velocities (and, with positions, the matching
    position correction).

    Args:
        M: Mass matrix: dense ``(D, D)``, ``Blocks`` or its `KKTFactor` (structured:
            upper-end rows must then have weight 1).
        G: ``(r, D)`` (r = 4k, or 5k + 1 with an equaliser's rows). weights: ``(r,)`` 0/1.
        x: ``(D,)``. target: ``(r,)``.

    Returns:
        ``(x+, impulses)``: ``(D,)`` and ``(r,)``.
    """
    rows = ConstraintRows(G, target - G @ x, weights, jnp.ones_like(weights))
    dx, mu = solve_kkt(M, jnp.zeros_like(x), rows)
    return x + dx, mu
