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
    2. per rope (batched over ropes), solve the reduced rope block for the load and for unit
       forces at its two lower-end DOFs (u_{i,2n}, theta_{i,2n});
    3. solve the small (3 + 2k) system of the conveyance and the attachment/torsion
       multipliers (the Schur complement), then back-substitute;
    4. the upper-end reactions follow from the eliminated rows.
    Cost grows linearly with the number of ropes, and as (2N)^3 per rope instead of D^3.
    The conveyance columns of the coupling rows are read from ``G``.
    """
    k, P, _ = A.ropes.shape
    N = P // 2
    w, c, r = weights, compliance, rhs_con
    top = jnp.array([0, N])
    free = jnp.array([m for m in range(P) if m not in (0, N)])
    bottom = jnp.array([N - 2, P - 3])  # positions of u_{2n}, theta_{2n} among the free DOFs
    rr = rhs_dyn[: k * P].reshape(k, P)
    rc = rhs_dyn[k * P:]
    xt = jnp.stack([r[:k], r[k:2 * k]], axis=1)  # prescribed top values, (k, 2)
    Aff = A.ropes[:, free][:, :, free]
    Aft = A.ropes[:, free][:, :, top]
    rhs_f = rr[:, free] - jnp.einsum("kab,kb->ka", Aft, xt)
    unit = jnp.zeros((P - 2, 2)).at[bottom, jnp.arange(2)].set(1.0)
    sol = jnp.linalg.solve(Aff, jnp.concatenate([rhs_f[:, :, None], jnp.broadcast_to(unit, (k, P - 2, 2))], axis=2))
    y, Z = sol[:, :, 0], sol[:, :, 1:]
    b = y[:, bottom]  # (k, 2) lower-end values under the load alone
    S = Z[:, bottom, :]  # (k, 2, 2) lower-end response to unit end forces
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
    rhs_small = jnp.concatenate([rc, (wi * (ri - b)).reshape(-1)])
    z = jnp.linalg.solve(small, rhs_small)
    xc, mu = z[:3], z[3:].reshape(k, 2)
    xf = y + jnp.einsum("kab,kb->ka", Z, mu)
    xr = jnp.zeros((k, P)).at[:, free].set(xf).at[:, top].set(xt)
    lam_top = jnp.einsum("kab,kb->ka", A.ropes[:, top], xr) - rr[:, top]  # (k, 2)
    lam = jnp.concatenate([lam_top[:, 0], lam_top[:, 1], mu[:, 0], mu[:, 1]])
    return jnp.concatenate([xr.reshape(-1), xc]), lam


def project(M, G, weights, x, target):
    """Mass-metric projection of ``x`` onto the active rows ``G x = target`` (weights 0/1).

        x+ = x - M^-1 G_a^T (G_a M^-1 G_a^T)^-1 (G_a x - target)

    This is the plastic impact law of MODEL.md section 5 applied to velocities (and, with
    positions, the matching position correction). Returns ``x+`` and the impulses ``(4k,)``.
    """
    dx, mu = solve_kkt(M, jnp.zeros_like(x), G, weights, jnp.ones_like(weights), target - G @ x)
    return x + dx, mu
