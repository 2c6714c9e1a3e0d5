"""Saddle-point (KKT) solves of the constrained system: dense reference and structured.

The blended system is ``A x - G^T lam = rhs``, ``w (G x - b) + (1 - w) c lam = 0`` with the
rows of :class:`jaxhoist.constraints.ConstraintRows`. The structured solve exploits that ropes
are coupled to each other and to the "small" DOFs (the conveyance's 3 today) only through the
constraints. It is split in two:

- :func:`factor` depends on the matrix ``A`` only (parameters, l, v, a, dt): the per-rope
  block-tridiagonal elimination and the ropes' lower-end response to unit end forces. Under
  ``vmap`` over designs that share parameters (drive-deviation sweeps) it stays unbatched:
  one factorisation per step serves the whole batch.
- :func:`solve_factored` applies it to one right-hand side and solves the small Schur system
  on the small DOFs, where the row weights (the slack mask) and any extra rows on the small
  DOFs enter.

Neither calls LAPACK (see :mod:`jaxhoist.tridiagonal`: a batched LU inside the time loop can
deadlock XLA's CPU thread pool); the dense ``(D, D)`` path of :func:`solve_kkt` is the pivoted
LU reference, for tests and one-off solves outside the time loop.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .assembly import Blocks
from .constraints import ConstraintRows
from .tridiagonal import CyclicFactor, block_tridiagonal_solve, cyclic_factor, cyclic_solve, gauss_jordan, inverse2, mm

__all__ = ["DENSE_ROPE_MAX", "KKTFactor", "block_tridiagonal_solve", "factor", "project", "rope_tridiagonal",
           "solve_factored", "solve_kkt"]

#: Up to this many elements per rope, :func:`factor` also forms the explicit inverse of each
#: reduced rope matrix ``(4n, 4n)``: a solve is then one small matrix product (one kernel, a
#: GEMM across designs under ``vmap``) instead of ~log2(n) levels of back-substitution. Its
#: O(n^2) cost stays below the levels' up to about this size (measured, benchmarks/RESULTS.md).
DENSE_ROPE_MAX = 8


class KKTFactor(NamedTuple):
    """Factorisation of a block-diagonal ``A`` (:class:`jaxhoist.assembly.Blocks`) for
    :func:`solve_factored`; independent of right-hand sides, row weights and row targets.

    Attributes:
        rope: Cyclic-reduction factor of the reduced rope matrices (blocks ``(k, n, 4, 4)``:
            the rope without its prescribed upper node, node-major (u, theta) pairs), or None
            when ``inverse`` is used.
        inverse: Explicit inverses of the reduced rope matrices ``(k, 4n, 4n)`` (n <=
            :data:`DENSE_ROPE_MAX`), or None.
        Z: Response of the free rope DOFs to unit forces on (u_{i,2n}, theta_{i,2n})
            ``(k, n, 4, 2)`` [m/N, rad/(N m)].
        T0: Columns of the upper node in block 0 ``(k, 4, 2)``.
        R0: Rows of the upper node over element 0's nodes ``(k, 2, 6)`` (node-major).
        small: The block of the small DOFs ``(m, m)`` (conveyance: m = 3).
    """

    rope: CyclicFactor | None
    inverse: jnp.ndarray | None
    Z: jnp.ndarray
    T0: jnp.ndarray
    R0: jnp.ndarray
    small: jnp.ndarray


def solve_kkt(A, rhs_dyn, rows: ConstraintRows):
    """Solve the blended saddle-point system.

    ``A x - G^T lam = rhs_dyn`` and ``w (G x - b) + (1 - w) c lam = 0``.

    Args:
        A: ``Blocks`` (structured: :func:`factor` then :func:`solve_factored`), a
            :class:`KKTFactor` (structured, factorisation reused), or a dense ``(D, D)``
            matrix (one dense LU with partial pivoting: the reference implementation).
        rhs_dyn: ``(D,)``.
        rows: The constraint rows (G, b, weights, compliance), ``(4k + e)`` of them: the 4k
            rope rows of :mod:`jaxhoist.constraints`, then ``e`` >= 0 extra rows that touch
            only the small DOFs (structured path; the dense path takes any rows).

    Returns:
        ``(x, lam)``: ``(D,)`` and ``(4k + e,)``.
    """
    if isinstance(A, Blocks):
        return solve_factored(factor(A), rhs_dyn, rows)
    if isinstance(A, KKTFactor):
        return solve_factored(A, rhs_dyn, rows)
    G, w = rows.G, rows.weights
    D = A.shape[0]
    top = jnp.concatenate([A, -G.T], axis=1)
    bottom = jnp.concatenate([w[:, None] * G, jnp.diag((1.0 - w) * rows.compliance)], axis=1)
    sol = jnp.linalg.solve(jnp.concatenate([top, bottom], axis=0), jnp.concatenate([rhs_dyn, w * rows.b]))
    return sol[:D], sol[D:]


def factor(A: Blocks) -> KKTFactor:
    """Factor a block-diagonal matrix for :func:`solve_factored` (no LAPACK).

    Per rope (vectorised over ropes): the upper-end rows fix u_{i,0} and theta_{i,0}, so those
    DOFs are eliminated; the reduced rope matrix is block tridiagonal in 4x4 blocks (nodes
    2j+1, 2j+2 of element j) and is factored by block cyclic reduction (O(n) work in
    ~log2(n) vectorised levels), or inverted explicitly for n <= :data:`DENSE_ROPE_MAX`; then
    the response to unit forces at the two lower-end DOFs (u_{i,2n}, theta_{i,2n}).

    Args:
        A: ``ropes`` ``(k, n, 6, 6)`` element matrices, ``conv`` ``(m, m)`` small block.

    Returns:
        The :class:`KKTFactor`. Depends on ``A`` only: shared by every right-hand side.
    """
    k, n = A.ropes.shape[:2]
    L, D, U, T0, R0 = rope_tridiagonal(A.ropes)
    cf = cyclic_factor(L, D, U)
    if n <= DENSE_ROPE_MAX:
        eye = jnp.broadcast_to(jnp.eye(4 * n, dtype=D.dtype).reshape(n, 4, 4 * n), (k, n, 4, 4 * n))
        inv = cyclic_solve(cf, eye).reshape(k, 4 * n, 4 * n)
        return KKTFactor(None, inv, inv[:, :, 4 * n - 2:].reshape(k, n, 4, 2), T0, R0, A.conv)
    unit = jnp.zeros((k, n, 4, 2), D.dtype).at[:, n - 1, 2:, :].set(jnp.eye(2))  # unit forces on u_2n, theta_2n
    return KKTFactor(cf, None, cyclic_solve(cf, unit), T0, R0, A.conv)


def _rope_solve(fac: KKTFactor, b):
    """Reduced rope solve for right-hand sides ``b`` ``(k, n, 4)``."""
    k, n = b.shape[:2]
    if fac.inverse is not None:
        return jnp.einsum("kij,kj->ki", fac.inverse, b.reshape(k, 4 * n)).reshape(k, n, 4)
    return cyclic_solve(fac.rope, b[..., None])[..., 0]


def solve_factored(fac: KKTFactor, rhs_dyn, rows: ConstraintRows):
    """Structured solve of the blended saddle-point system with a :func:`factor` of ``A``.

    1. eliminate the prescribed upper ends (upper-end rows must have weight 1) and solve the
       reduced rope systems for the load (one application of the factor);
    2. eliminate each rope's two attachment/torsion multipliers (2x2 blocks, closed form):
       ``mu_i = (W_i S_i + (1 - W_i) C_i)^-1 W_i (r_i - y_i - H_i x_s)``, S_i the lower-end
       response, H_i the rows' small-DOF columns (read from G);
    3. solve the small Schur system on the small DOFs x_s, bordered by the extra rows
       (beyond 4k, touching only small DOFs), by Gauss-Jordan: with a mass (or the ropes'
       end stiffness) on the small diagonal its leading minors are safely non-zero;
    4. back-substitute; the upper-end reactions follow from the eliminated rows.

    Args:
        fac: :func:`factor` of A.
        rhs_dyn: ``(D,)`` with D = k 2N + m.
        rows: ``4k + e`` rows (see :func:`solve_kkt`).

    Returns:
        ``(x, lam)``: ``(D,)`` and ``(4k + e,)``.
    """
    k, n = fac.Z.shape[:2]
    N = 2 * n + 1
    P = 2 * N
    m = fac.small.shape[-1]
    G, w, c, r = rows.G, rows.weights, rows.compliance, rows.b
    rr = rhs_dyn[: k * P].reshape(k, P)
    rc = rhs_dyn[k * P:]
    xt = jnp.stack([r[:k], r[k:2 * k]], axis=1)  # prescribed top values (u, theta), (k, 2)
    nodal = jnp.stack([rr[:, :N], rr[:, N:]], axis=-1)  # (k, N, 2): node-major (u, theta)
    b = nodal[:, 1:].reshape(k, n, 4)
    b = b.at[:, 0].add(-mm(fac.T0, xt[..., None])[..., 0])  # the top node's columns, moved right
    y = _rope_solve(fac, b)  # (k, n, 4)
    bnd = y[:, n - 1, 2:]  # (k, 2) lower-end values under the load alone
    S = fac.Z[:, n - 1, 2:, :]  # (k, 2, 2) lower-end response to unit end forces
    # Coupling rows of rope i on the small DOFs: rows (2k + i, 3k + i) of G.
    H = jnp.stack([G[2 * k:3 * k, k * P:], G[3 * k:4 * k, k * P:]], axis=1)  # (k, 2, m)
    wi, ci, ri = (jnp.stack([x[2 * k:3 * k], x[3 * k:4 * k]], axis=1) for x in (w, c, r))
    blend = wi[:, :, None] * S + jnp.eye(2) * ((1.0 - wi) * ci)[:, :, None]  # (k, 2, 2)
    Pw = inverse2(blend) * wi[:, None, :]  # blend^-1 W
    PH = mm(Pw, H)  # (k, 2, m)
    Pg = mm(Pw, (ri - bnd)[..., None])[..., 0]  # (k, 2)
    schur = fac.small + jnp.sum(H[:, :, :, None] * PH[:, :, None, :], axis=(0, 1))  # (m, m)
    rhs_s = rc + jnp.sum(H * Pg[:, :, None], axis=(0, 1))
    e = G.shape[0] - 4 * k
    if e:
        Ge, we, ce, be = G[4 * k:, k * P:], w[4 * k:], c[4 * k:], r[4 * k:]
        top = jnp.concatenate([schur, -Ge.T], axis=1)
        bottom = jnp.concatenate([we[:, None] * Ge, jnp.diag((1.0 - we) * ce)], axis=1)
        z = gauss_jordan(jnp.concatenate([top, bottom], axis=0), jnp.concatenate([rhs_s, we * be])[:, None])[:, 0]
        xs, lam_extra = z[:m], z[m:]
    else:
        xs, lam_extra = gauss_jordan(schur, rhs_s[:, None])[:, 0], jnp.zeros((0,), rhs_dyn.dtype)
    mu = Pg - mm(PH, xs[:, None])[..., 0]  # (k, 2)
    xf = (y + mm(fac.Z, mu[:, None, :, None])[..., 0]).reshape(k, 2 * n, 2)
    nodes = jnp.concatenate([xt[:, None, :], xf], axis=1)  # (k, N, 2)
    xr = jnp.concatenate([nodes[..., 0], nodes[..., 1]], axis=1)
    # Reactions: the top node's rows of element 0 times its nodes, minus the load there.
    lam_top = mm(fac.R0, nodes[:, :3].reshape(k, 6, 1))[..., 0] - nodal[:, 0]  # (k, 2)
    lam = jnp.concatenate([lam_top[:, 0], lam_top[:, 1], mu[:, 0], mu[:, 1], lam_extra])
    return jnp.concatenate([xr.reshape(-1), xs]), lam


# Element DOFs (u_a, u_b, u_c, theta_a, theta_b, theta_c) in node-major order (u_a, theta_a, ...).
_NODE_MAJOR = np.array([0, 3, 1, 4, 2, 5])


def rope_tridiagonal(E):
    """Block-tridiagonal form of ropes given by element matrices ``E`` ``(k, n, 6, 6)``.

    Unknown block j (0-based) holds the node-major DOFs (u, theta) of nodes 2j+1, 2j+2; node 0
    (the prescribed upper end) is left out. Returns L, D, U ``(k, n, 4, 4)`` (row block j with
    column blocks j-1, j, j+1; L_0 = U_{n-1} = 0), T0 ``(k, 4, 2)`` (block 0 on node 0) and
    R0 ``(k, 2, 6)`` (node 0's rows over element 0's nodes, node-major). Static slices only.
    """
    k, n = E.shape[:2]
    e = E[:, :, _NODE_MAJOR][:, :, :, _NODE_MAJOR].reshape(k, n, 3, 2, 3, 2)  # [node a, dof, node b, dof]
    own = e[:, :, 1:, :, 1:, :].reshape(k, n, 4, 4)
    # Element j >= 1 also contributes its first node (2j, the second node of block j-1).
    corner = jnp.pad(e[:, 1:, 0, :, 0, :], ((0, 0), (0, 1), (2, 0), (2, 0)))
    upper = jnp.pad(e[:, 1:, 0, :, 1:, :].reshape(k, n - 1, 2, 4), ((0, 0), (0, 1), (2, 0), (0, 0)))
    lower = jnp.pad(e[:, 1:, 1:, :, 0, :].reshape(k, n - 1, 4, 2), ((0, 0), (1, 0), (0, 0), (2, 0)))
    T0 = e[:, 0, 1:, :, 0, :].reshape(k, 4, 2)
    R0 = e[:, 0, 0, :, :, :].reshape(k, 2, 6)
    return lower, own + corner, upper, T0, R0


def project(M, G, weights, x, target):
    """Mass-metric projection of ``x`` onto the active rows ``G x = target`` (weights 0/1).

    ``x+ = x - M^-1 G_a^T (G_a M^-1 G_a^T)^-1 (G_a x - target)``: the plastic impact law
    (docs/model.md, "Slack ropes") applied to velocities (and, with positions, the matching
    position correction).

    Args:
        M: Mass matrix: dense ``(D, D)``, ``Blocks`` or its :class:`KKTFactor` (structured:
            upper-end rows must then have weight 1).
        G: ``(4k, D)``. weights: ``(4k,)`` 0/1. x: ``(D,)``. target: ``(4k,)``.

    Returns:
        ``(x+, impulses)``: ``(D,)`` and ``(4k,)``.
    """
    rows = ConstraintRows(G, target - G @ x, weights, jnp.ones_like(weights))
    dx, mu = solve_kkt(M, jnp.zeros_like(x), rows)
    return x + dx, mu
