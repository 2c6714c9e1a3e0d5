"""Constraints (11)-(13), (20)-(24) with masked blending of the attachment rows.

Rows, 4k in all, always present (static shapes), in this order:
  ``[0, k)``    upper end        u_{i,0} - e_i(t)            = 0   (20)-(21)
  ``[k, 2k)``   upper end        theta_{i,0}                 = 0
  ``[2k, 3k)``  attachment       u_{i,2n} - u_c - s_i d phi_c = 0  (11), blended by mask m_i
  ``[3k, 4k)``  torsion          theta_{i,2n} - theta_c       = 0  (12)
All rows are linear in the DOFs, G Q = b(t). Multipliers lambda are the forces (or torques)
applied to the DOFs along G^T: lambda of an upper-end row is the drum's force on node 0
(downward positive), of an attachment row the conveyance's force on the rope's lower end.

Blending (MODEL.md section 5): row r reads  m_r (G_r Q - b_r) + (1 - m_r) lambda_r / s_r = 0,
so m = 1 is the exact constraint, m = 0 removes it (lambda = 0), and 0 < m < 1 is a
compliant link of stiffness s m / (1 - m).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .assembly import Blocks, Layout


def matrix(params, layout: Layout):
    """Constraint matrix G, shape ``(4k, D)``."""
    k, n = layout.k, layout.n
    ropes = jnp.arange(k)
    last = 2 * n
    G = jnp.zeros((4 * k, layout.size))
    c = layout.conveyance
    G = G.at[ropes, layout.u(ropes, 0)].set(1.0)
    G = G.at[k + ropes, layout.theta(ropes, 0)].set(1.0)
    G = G.at[2 * k + ropes, layout.u(ropes, last)].set(1.0)
    G = G.at[2 * k + ropes, c].set(-1.0)
    G = G.at[2 * k + ropes, c + 2].set(-params.offsets * params.d)
    G = G.at[3 * k + ropes, layout.theta(ropes, last)].set(1.0)
    G = G.at[3 * k + ropes, c + 1].set(-1.0)
    return G


def rhs(e):
    """Right-hand side b of G Q = b for upper-end values ``e`` ``(k,)``: shape ``(4k,)``."""
    return jnp.concatenate([e, jnp.zeros(3 * e.shape[0])])


def row_weights(mask):
    """Blending weight of every row ``(4k,)`` from the attachment mask ``(k,)``."""
    one = jnp.ones_like(mask)
    return jnp.concatenate([one, one, mask, one])


def link_stiffness(params, length, n: int):
    """Stiffness scale s [N/m] of the compliant attachment link: Qa over an element length."""
    return params.Qa * n / length


def solve_kkt(A, rhs_dyn, G, weights, compliance, rhs_con):
    """Solve the blended saddle-point system

        A x - G^T lam = rhs_dyn
        w * (G x) + (1 - w) * compliance * lam = w * rhs_con

    Returns ``x`` ``(D,)`` and ``lam`` ``(4k,)``. ``A`` given as ``Blocks`` uses the structured
    elimination of :func:`solve_blocks` (upper-end rows must then have weight 1); a dense
    ``A`` uses one dense LU with partial pivoting (the reference implementation).
    """
    if isinstance(A, Blocks):
        return solve_blocks(A, rhs_dyn, G, weights, compliance, rhs_con)
    D = A.shape[0]
    w = weights
    top = jnp.concatenate([A, -G.T], axis=1)
    bottom = jnp.concatenate([w[:, None] * G, jnp.diag((1.0 - w) * compliance)], axis=1)
    sol = jnp.linalg.solve(jnp.concatenate([top, bottom], axis=0),
                           jnp.concatenate([rhs_dyn, w * rhs_con]))
    return sol[:D], sol[D:]


def solve_blocks(A: Blocks, rhs_dyn, G, weights, compliance, rhs_con):
    """Structured solve of the blended saddle-point system for block-diagonal ``A``.

    1. the upper-end rows fix u_{i,0} and theta_{i,0}: eliminate those DOFs;
    2. per rope (batched over ropes), solve the reduced rope system for the load and for unit
       forces at its two lower-end DOFs (u_{i,2n}, theta_{i,2n}). The reduced rope matrix is
       block tridiagonal in 4x4 blocks (nodes 2j+1, 2j+2 of element j): it is solved by block
       cyclic reduction (:func:`block_tridiagonal_solve`), O(n) work in ~log2(n) vectorised
       levels, with no dense matrix formed;
    3. solve the small (3 + 2k) system of the conveyance and the attachment/torsion
       multipliers (the Schur complement), then back-substitute;
    4. the upper-end reactions follow from the eliminated rows.
    The conveyance columns of the coupling rows are read from ``G``.
    """
    k, n = A.ropes.shape[:2]
    N = 2 * n + 1
    P = 2 * N
    w, c, r = weights, compliance, rhs_con
    L, D, U, T0, R0 = _rope_tridiagonal(A.ropes)
    rr = rhs_dyn[: k * P].reshape(k, P)
    rc = rhs_dyn[k * P:]
    xt = jnp.stack([r[:k], r[k:2 * k]], axis=1)  # prescribed top values (u, theta), (k, 2)
    nodal = jnp.stack([rr[:, :N], rr[:, N:]], axis=-1)  # (k, N, 2): node-major (u, theta)
    b = nodal[:, 1:].reshape(k, n, 4)
    b = b.at[:, 0].add(-jnp.einsum("kab,kb->ka", T0, xt))  # the top node's columns, moved right
    unit = jnp.zeros((n, 4, 2)).at[n - 1, 2:, :].set(jnp.eye(2))  # unit forces on u_2n, theta_2n
    rhs = jnp.concatenate([b[..., None], jnp.broadcast_to(unit, (k, n, 4, 2))], axis=-1)
    X = block_tridiagonal_solve(L, D, U, rhs)  # (k, n, 4, 3)
    y, Z = X[..., 0], X[..., 1:]
    bnd = y[:, n - 1, 2:]  # (k, 2) lower-end values under the load alone
    S = Z[:, n - 1, 2:, :]  # (k, 2, 2) lower-end response to unit end forces
    # Coupling rows of rope i on the conveyance DOFs: rows (2k + i, 3k + i) of G.
    Hc = jnp.stack([G[2 * k:3 * k, k * P:], G[3 * k:, k * P:]], axis=1)  # (k, 2, 3)
    wi = jnp.stack([w[2 * k:3 * k], w[3 * k:]], axis=1)
    ci = jnp.stack([c[2 * k:3 * k], c[3 * k:]], axis=1)
    ri = jnp.stack([r[2 * k:3 * k], r[3 * k:]], axis=1)
    top_rows = jnp.concatenate([A.conv, -jnp.transpose(Hc, (2, 0, 1)).reshape(3, 2 * k)], axis=1)
    diag = wi[:, :, None] * S + jnp.eye(2)[None] * ((1 - wi) * ci)[:, :, None]  # (k, 2, 2)
    diag_full = jnp.zeros((k, 2, k, 2)).at[jnp.arange(k), :, jnp.arange(k), :].set(diag).reshape(2 * k, 2 * k)
    bottom_rows = jnp.concatenate([(wi[:, :, None] * Hc).reshape(2 * k, 3), diag_full], axis=1)
    small = jnp.concatenate([top_rows, bottom_rows], axis=0)
    rhs_small = jnp.concatenate([rc, (wi * (ri - bnd)).reshape(-1)])
    z = jnp.linalg.solve(small, rhs_small)  # pivoted: A may be K alone (no u_c stiffness)
    xc, mu = z[:3], z[3:].reshape(k, 2)
    xf = (y + jnp.einsum("knab,kb->kna", Z, mu)).reshape(k, 2 * n, 2)
    nodes = jnp.concatenate([xt[:, None, :], xf], axis=1)  # (k, N, 2)
    xr = jnp.concatenate([nodes[..., 0], nodes[..., 1]], axis=1)
    # Reactions: the top node's rows of element 0 times its nodes, minus the load there.
    lam_top = jnp.einsum("kab,kb->ka", R0, nodes[:, :3].reshape(k, 6)) - nodal[:, 0]  # (k, 2)
    lam = jnp.concatenate([lam_top[:, 0], lam_top[:, 1], mu[:, 0], mu[:, 1]])
    return jnp.concatenate([xr.reshape(-1), xc]), lam


# Element DOFs (u_a, u_b, u_c, theta_a, theta_b, theta_c) in node-major order (u_a, theta_a, ...).
_NODE_MAJOR = np.array([0, 3, 1, 4, 2, 5])


def _rope_tridiagonal(E):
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


def _mm(a, b):
    """Batched small matrix product written as a fused multiply-reduce."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def _small_solve(A, B):
    """Solve A X = B for batches of small matrices ``(..., s, s)`` by Gauss-Jordan, no pivoting.

    For the diagonally dominant, positive-definite-like blocks of a rope (mass plus stiffness,
    or either alone with the upper end fixed); ``s`` steps of vectorised elementwise work.
    """
    s = A.shape[-1]
    M = jnp.concatenate([A, B], axis=-1)
    for i in range(s):
        pivot = M[..., i:i + 1, :] / M[..., i:i + 1, i:i + 1]
        unit = (jnp.arange(s) == i).astype(M.dtype)[:, None]
        M = M - (M[..., :, i:i + 1] - unit) * pivot
    return M[..., s:]


def block_tridiagonal_solve(L, D, U, B):
    """Solve L_j x_{j-1} + D_j x_j + U_j x_{j+1} = B_j for j = 0..m-1 (L_0 = U_{m-1} = 0).

    L, D, U ``(..., m, s, s)``, B ``(..., m, s, r)``; returns X ``(..., m, s, r)``. Block cyclic
    reduction: eliminate the odd blocks (all at once), recurse on the even ones, back-substitute;
    ceil(log2 m) levels, O(m) work, no loop over blocks.
    """
    m, s = D.shape[-3], D.shape[-1]
    if m == 1:
        return _small_solve(D, B)
    if m % 2:  # pad with a decoupled identity block
        pad = lambda x: jnp.concatenate([x, jnp.zeros_like(x[..., :1, :, :])], axis=-3)  # noqa: E731
        eye = jnp.broadcast_to(jnp.eye(s, dtype=D.dtype), D[..., :1, :, :].shape)
        return block_tridiagonal_solve(pad(L), jnp.concatenate([D, eye], axis=-3), pad(U), pad(B))[..., :m, :, :]
    Le, De, Ue, Be = (x[..., 0::2, :, :] for x in (L, D, U, B))
    Lo, Do, Uo, Bo = (x[..., 1::2, :, :] for x in (L, D, U, B))
    Y = _small_solve(Do, jnp.concatenate([Lo, Uo, Bo], axis=-1))
    DL, DU, DB = Y[..., :s], Y[..., s:2 * s], Y[..., 2 * s:]

    def left(x):  # the quantity of odd block 2i-1 seen from even block 2i (zero for i = 0)
        return jnp.concatenate([jnp.zeros_like(x[..., :1, :, :]), x[..., :-1, :, :]], axis=-3)

    Xe = block_tridiagonal_solve(-_mm(Le, left(DL)), De - _mm(Le, left(DU)) - _mm(Ue, DL), -_mm(Ue, DU),
                                 Be - _mm(Le, left(DB)) - _mm(Ue, DB))
    nxt = jnp.concatenate([Xe[..., 1:, :, :], jnp.zeros_like(Xe[..., :1, :, :])], axis=-3)
    Xo = DB - _mm(DL, Xe) - _mm(DU, nxt)
    return jnp.stack([Xe, Xo], axis=-3).reshape(B.shape)


def project(M, G, weights, x, target):
    """Mass-metric projection of ``x`` onto the active rows ``G x = target`` (weights 0/1).

        x+ = x - M^-1 G_a^T (G_a M^-1 G_a^T)^-1 (G_a x - target)

    This is the plastic impact law of MODEL.md section 5 applied to velocities (and, with
    positions, the matching position correction). Returns ``x+`` and the impulses ``(4k,)``.
    """
    dx, mu = solve_kkt(M, jnp.zeros_like(x), G, weights, jnp.ones_like(weights), target - G @ x)
    return x + dx, mu
