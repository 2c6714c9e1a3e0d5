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

from .assembly import Layout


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

    Returns ``x`` ``(D,)`` and ``lam`` ``(4k,)``. Dense LU with partial pivoting.
    """
    D = A.shape[0]
    w = weights
    top = jnp.concatenate([A, -G.T], axis=1)
    bottom = jnp.concatenate([w[:, None] * G, jnp.diag((1.0 - w) * compliance)], axis=1)
    sol = jnp.linalg.solve(jnp.concatenate([top, bottom], axis=0),
                           jnp.concatenate([rhs_dyn, w * rhs_con]))
    return sol[:D], sol[D:]


def project(M, G, weights, x, target):
    """Mass-metric projection of ``x`` onto the active rows ``G x = target`` (weights 0/1).

        x+ = x - M^-1 G_a^T (G_a M^-1 G_a^T)^-1 (G_a x - target)

    This is the plastic impact law of MODEL.md section 5 applied to velocities (and, with
    positions, the matching position correction). Returns ``x+`` and the impulses ``(4k,)``.
    """
    dx, mu = solve_kkt(M, jnp.zeros(M.shape[0]), G, weights, jnp.ones_like(weights), target - G @ x)
    return x + dx, mu
