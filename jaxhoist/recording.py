"""Outputs of one state: loads at the rope ends, residuals, validity; interval means."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax.numpy as jnp

from .constraints import rhs, row_weights
from .elements import shape
from .equaliser import extra_residual
from .result import DIVERGENCE_FACTOR, Result

# How record="mean" reduces each Result field over an interval (all others: the mean).
INTERVAL_RULES = {"t": "last", "constraint_residual": "max", "slack": "any", "valid": "all"}


def bottom_strains(Q, layout, length):
    """Strain eps = u_x and twist phi = theta_x at x = l of every rope, each ``(k,)``.

    From the last element's own shape functions: N_x = (n / l) dN/ds at s = 1.
    """
    n = layout.n
    dN1 = shape(jnp.float64(1.0))[1] * n / length
    ropes = jnp.arange(layout.k)[:, None]
    nodes = 2 * n - 2 + jnp.arange(3)[None, :]
    return Q[layout.u(ropes, nodes)] @ dN1, Q[layout.theta(ropes, nodes)] @ dN1


def bottom_loads(params, Q, layout, length):
    """Tension [N] (eqs. 4, 6) and torque [N m] (eqs. 5, 7) at x = l, each ``(k,)``."""
    eps, phi = bottom_strains(Q, layout, length)
    T0 = params.static_tension
    return T0 + params.Qa * eps + params.Qb * phi, T0 * params.Qc / params.Qa + params.Qc * eps + params.Qd * phi


def record(params, cfg, layout, G, state, t, length, e) -> Result:
    """Outputs of one state (no extra solves: reactions come from the stored multipliers).

    Args:
        params: Hoist parameters. cfg: Solver configuration. layout: DOF layout.
        G: Constraint matrix ``(r, D)`` (r = 4k, or 5k + 1 with an equaliser).
        state: A `jaxhoist.stepping.State`.
        t: Time [s]; length: l(t) [m]; e: upper-end deviation ``(k,)`` [m] at t.

    Returns:
        One sample of `jaxhoist.result.Result` (no time axis).
    """
    k = layout.k
    T_b, M_b = bottom_loads(params, state.Q, layout, length)
    c = layout.conveyance
    # Smooth contact rows are compliant by design: only exact rows count.
    w = row_weights(jnp.zeros_like(state.mask) if cfg.slack == "smooth" else state.mask)
    if params.equaliser is None:
        resid = jnp.max(jnp.where(w > 0.5, jnp.abs(G @ state.Q - rhs(e)), 0.0))
        stroke = None
    else:
        resid = jnp.max(jnp.where(w > 0.5, jnp.abs(G[: 4 * k] @ state.Q - rhs(e)), 0.0))
        resid = jnp.maximum(resid, extra_residual(params, G, state.Q, state.stop))
        stroke = state.Q[layout.piston(jnp.arange(k))]
    finite = jnp.all(jnp.isfinite(jnp.concatenate([state.Q, state.V, state.A, state.lam])))
    bound = DIVERGENCE_FACTOR * (params.static_tension + jnp.max(params.rho) * params.g * length)
    within = jnp.all(jnp.abs(T_b) < bound) & jnp.all(jnp.abs(state.lam[:k]) < bound)
    return Result(
        t=t,
        length=length,
        tension_bottom=T_b,
        tension_top=-state.lam[:k],
        torque_top=-state.lam[k : 2 * k],
        torque_bottom=M_b,
        conveyance_disp=state.Q[c : c + 3],
        conveyance_acc=state.A[c : c + 3],
        slack=state.mask < 0.5,
        mask=state.mask,
        deviation=e,
        constraint_residual=resid,
        valid=finite & within,
        equaliser_stroke=stroke,
    )


def interval_start(shapes: Result) -> Result:
    """The neutral start of `accumulate` for records of the given shapes."""
    start = {"any": False, "all": True}
    fields: dict[str, Any] = {
        name: None if x is None else jnp.full(x.shape, start.get(INTERVAL_RULES.get(name, ""), 0), x.dtype)
        for name, x in shapes._asdict().items()
    }
    return Result(**fields)


def accumulate(acc: Result, rec: Result) -> Result:
    """Fold one step's record into the interval accumulator (sums, last t, max, any, all)."""
    ops: dict[str, Callable] = {
        "last": lambda a, r: r,
        "max": jnp.maximum,
        "any": jnp.logical_or,
        "all": jnp.logical_and,
    }
    fields: dict[str, Any] = {
        name: None if a is None else ops.get(INTERVAL_RULES.get(name, ""), jnp.add)(a, r)
        for name, a, r in zip(Result._fields, acc, rec, strict=True)
    }
    return Result(**fields)


def reduce_interval(acc: Result, steps: int) -> Result:
    """Divide the summed fields by the number of steps of the interval."""
    fields: dict[str, Any] = {
        name: a if (name in INTERVAL_RULES or a is None) else a / steps
        for name, a in zip(Result._fields, acc, strict=True)
    }
    return Result(**fields)
