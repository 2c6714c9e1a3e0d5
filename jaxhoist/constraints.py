"""Constraints (11)-(13), (20)-(24) with masked blending of the attachment rows.

Rows, 4k in all, always present (static shapes), in this order:
  ``[0, k)``    upper end        u_{i,0} - e_i(t)            = 0   (20)-(21)
  ``[k, 2k)``   upper end        theta_{i,0}                 = 0
  ``[2k, 3k)``  attachment       u_{i,2n} - u_c - s_i d phi_c = 0  (11), blended by mask m_i
  ``[3k, 4k)``  torsion          theta_{i,2n} - theta_c       = 0  (12)
All rows are linear in the DOFs, G Q = b(t). Multipliers lambda are the forces (or torques)
applied to the DOFs along G^T: lambda of an upper-end row is the drum's force on node 0
(downward positive), of an attachment row the conveyance's force on the rope's lower end.

With a tension equaliser (``params.equaliser``, docs/equaliser.md) the attachment rows read
u_{i,2n} - u_c - s_i d phi_c - y_i = 0 and 1 + k rows follow, on the pistons only:
  ``4k``             volume           sum_i A_i y_i = 0   (multiplier: circuit pressure [Pa])
  ``[4k+1, 5k+1)``   end stops        y_i = sigma_i stroke_i, blended by |sigma_i|

Blending (docs/model.md, "Slack ropes"): row r reads  m_r (G_r Q - b_r) + (1 - m_r) lambda_r / s_r = 0,
so m = 1 is the exact constraint, m = 0 removes it (lambda = 0), and 0 < m < 1 is a
compliant link of stiffness s m / (1 - m).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .assembly import Layout
from .equaliser import extra_weights, with_stops


def matrix(params, layout: Layout):
    """Constraint matrix G, shape ``(4k, D)`` (``(5k + 1, D)`` with an equaliser)."""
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
    if params.equaliser is None:
        return G
    y = layout.piston(ropes)
    G = G.at[2 * k + ropes, y].set(-1.0)
    extra = jnp.zeros((1 + k, layout.size)).at[0, y].set(params.equaliser.area).at[1 + ropes, y].set(1.0)
    return jnp.concatenate([G, extra])


def rhs(e):
    """Right-hand side b of G Q = b for upper-end values ``e`` ``(k,)``: shape ``(4k,)``."""
    return jnp.concatenate([e, jnp.zeros(3 * e.shape[0])])


def row_weights(mask, extra=None):
    """Blending weight of every row ``(4k,)`` from the attachment mask ``(k,)``, followed by
    the ``extra`` rows' weights (equaliser rows) when given."""
    one = jnp.ones_like(mask)
    if extra is None:
        return jnp.concatenate([one, one, mask, one])
    return jnp.concatenate([one, one, mask, one, extra])


def link_stiffness(params, length, n: int):
    """Stiffness scale s [N/m] of the compliant attachment link: Qa over an element length."""
    return params.Qa * n / length


class ConstraintRows(NamedTuple):
    """The blended constraint rows of one solve.

    Row r reads ``w_r (G_r x - b_r) + (1 - w_r) c_r lam_r = 0``.

    Attributes:
        G: Constraint matrix ``(r, D)``: r = 4k, or 5k + 1 with an equaliser.
        b: Right-hand side ``(r,)`` [m, rad; m^3 for the volume row] (or its rate, for
            velocity-level solves).
        weights: Blending weights w ``(r,)`` in [0, 1] (1: exact row, 0: removed).
        compliance: Row compliances c ``(r,)`` [m/N; m^3/Pa for the volume row]; used where
            0 < w < 1 and, for w = 0, must be non-zero (lam = 0).
    """

    G: jnp.ndarray
    b: jnp.ndarray
    weights: jnp.ndarray
    compliance: jnp.ndarray


def state_weights(params, mask, stop, exact_only: bool = False):
    """Row weights of a state ``(4k,)`` (``(5k + 1,)`` with an equaliser).

    Args:
        params: Hoist parameters. mask: Attachment mask ``(k,)``.
        stop: The equaliser's stop mask ``(k,)`` in {-1, 0, +1} (None without an equaliser):
            its volume row and engaged stops follow the rope rows.
        exact_only: Drop a compressible volume row (impact projections: the oil spring
            constrains no velocity).
    """
    if stop is None:
        return row_weights(mask)
    return row_weights(mask, extra_weights(params, stop, exact_only))


def state_targets(params, b, stop):
    """Row targets ``b`` of a state: with an equaliser (``stop`` not None) its stop rows set to
    sigma_i stroke_i [m]; ``b`` unchanged otherwise."""
    return b if stop is None else with_stops(params, b, stop)


def impact_weights(params, mask, stop, smooth: bool):
    """Row weights ``(2, 5k + 1)`` of the impact projections of positions and of velocities
    with an equaliser (exact rows only: a compressible volume row is dropped).

    ``smooth`` (``slack="smooth"``): a contact is a force law, so positions keep their contact
    gaps (attachment rows off) and velocities are projected with the tight contacts bound (a
    piston that stops stops its rope end with it: no kick to the stiff contact). Otherwise
    both use the attachment ``mask`` ``(k,)``.
    """
    at_q, at_v = mask, mask
    if smooth:
        at_q, at_v = jnp.zeros_like(mask), (mask > 0.5).astype(mask.dtype)
    return jnp.stack([state_weights(params, at, stop, exact_only=True) for at in (at_q, at_v)])
