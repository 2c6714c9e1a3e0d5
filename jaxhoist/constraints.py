"""Constraints (11)-(13), (20)-(24) with masked blending of the attachment rows.

Rows, 4k in all, always present (static shapes), in this order:
  ``[0, k)``    upper end        u_{i,0} - e_i(t)            = 0   (20)-(21)
  ``[k, 2k)``   upper end        theta_{i,0}                 = 0
  ``[2k, 3k)``  attachment       u_{i,2n} - u_c - s_i d phi_c = 0  (11), blended by mask m_i
  ``[3k, 4k)``  torsion          theta_{i,2n} - theta_c       = 0  (12)
All rows are linear in the DOFs, G Q = b(t). Multipliers lambda are the forces (or torques)
applied to the DOFs along G^T: lambda of an upper-end row is the drum's force on node 0
(downward positive), of an attachment row the conveyance's force on the rope's lower end.

Blending (docs/model.md, "Slack ropes"): row r reads  m_r (G_r Q - b_r) + (1 - m_r) lambda_r / s_r = 0,
so m = 1 is the exact constraint, m = 0 removes it (lambda = 0), and 0 < m < 1 is a
compliant link of stiffness s m / (1 - m).
"""

from __future__ import annotations

from typing import NamedTuple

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


class ConstraintRows(NamedTuple):
    """The blended constraint rows of one solve.

    Row r reads ``w_r (G_r x - b_r) + (1 - w_r) c_r lam_r = 0``.

    Attributes:
        G: Constraint matrix ``(4k, D)``.
        b: Right-hand side ``(4k,)`` [m, rad] (or its rate, for velocity-level solves).
        weights: Blending weights w ``(4k,)`` in [0, 1] (1: exact row, 0: removed).
        compliance: Row compliances c ``(4k,)`` [m/N]; used where 0 < w < 1.
    """

    G: jnp.ndarray
    b: jnp.ndarray
    weights: jnp.ndarray
    compliance: jnp.ndarray
