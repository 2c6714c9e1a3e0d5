"""The slack law: which attachments are active, and the smooth tension-only contact.

"hard": the paper's 0/1 switching (a tight rope goes slack when its bottom tension drops
below zero, a slack rope re-attaches when its end catches up with the conveyance, with a
plastic impact handled by `jaxhoist.stepping`). "smooth": a tension-only contact force
lambda(gap) = (m_c g / k) exp(-gap / delta), solved by Newton iterations inside the step, for
gradients. "off": always tight. See docs/model.md, "Slack ropes".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .constraints import ConstraintRows, row_weights
from .kkt import factor as kkt_factor
from .newmark import dynamic_load, step_acceleration, step_matrix
from .recording import bottom_loads
from .solver import SolverConfig, coefficients

#: Mask value of a smooth contact whose force equals this fraction of the static load.
SMOOTH_MASK_FORCE = 0.01


def gaps(G, Q, k: int):
    """Attachment gaps u_{i,2n} - u_c - s_i d phi_c [m], ``(k,)`` (> 0: excess rope)."""
    return (G @ Q)[2 * k : 3 * k]


def contact_length(params, cfg: SolverConfig, length):
    """Width delta [m] of the smooth contact, ``(k,)``: temperature x static element stretch."""
    return cfg.temperature * params.static_tension * (length / cfg.n_elements) / params.Qa


def contact_force(params, cfg: SolverConfig, length, gap):
    """Smooth tension-only contact law lambda(gap) = (m_c g / k) exp(-gap / delta) [N], ``(k,)``.

    Equal to the static load at gap = 0 (so the static state is an equilibrium of it), -> 0
    when the rope end hangs free (gap >> delta), rigid as delta -> 0.
    """
    return params.static_tension * jnp.exp(jnp.minimum(-gap / contact_length(params, cfg, length), 50.0))


def new_mask(params, cfg: SolverConfig, layout, G, Q, mask, length):
    """Attachment mask ``(k,)`` after a step.

    hard: tight -> slack when T(l) < 0, slack -> tight when gap <= 0. smooth: the contact force
    relative to ``SMOOTH_MASK_FORCE`` of the static load (1/2 at that force). off: ones.
    """
    if cfg.slack == "off":
        return jnp.ones_like(mask)
    gap = gaps(G, Q, layout.k)
    if cfg.slack == "hard":
        T, _ = bottom_loads(params, Q, layout, length)
        return jnp.where(mask > 0.5, T >= 0.0, gap <= 0.0).astype(mask.dtype)
    force = contact_force(params, cfg, length, gap)
    return force / (force + SMOOTH_MASK_FORCE * params.static_tension)


def smooth_step(params, cfg: SolverConfig, G, system, rows: ConstraintRows, length, Qp, Vp, dt, factor=None, load=None):
    """Step accelerations with the smooth contact law, by Newton iterations on the rope-end gaps.

    Each iteration linearises lambda(g) about the current gaps g_j: the attachment row reads
    lambda + kappa G A = lambda_j (1 + (g_j - g_p) / delta), kappa = lambda_j beta dt^2 / delta,
    written as a blended row with weight kappa / (1 + kappa) (0 when the rope is slack).

    Args:
        params: Hoist parameters.
        cfg: Solver configuration.
        G: Constraint matrix ``(4k, D)``.
        system: ``(M, C, K, F)`` at t_{n+1}.
        rows: Constraint rows at t_{n+1} (b, compliance; the weights are replaced here).
        length: l(t_{n+1}) [m].
        Qp: Displacement predictor of `jaxhoist.newmark.alpha_predict` ``(D,)``.
        Vp: Velocity predictor ``(D,)``.
        dt: Step [s].
        factor: Optional `jaxhoist.kkt.KKTFactor` of the step matrix: the iterations
            change only the row weights and targets, so one factorisation serves them all.
        load: Optional F - C Vp - K Qp (`jaxhoist.newmark.dynamic_load`), likewise shared.

    Returns:
        ``(A, lam)`` of the last iteration.
    """
    co = coefficients(cfg)
    beta, gamma = co.beta_eff, co.gamma_eff
    k = params.n_ropes
    att = slice(2 * k, 3 * k)
    delta = contact_length(params, cfg, length)
    g_p = (G @ Qp)[att]
    one = jnp.ones(k)
    fac = factor if factor is not None else kkt_factor(step_matrix(system, dt, beta, gamma))
    load = dynamic_load(system, Vp, Qp) if load is None else load

    def newton(g_j, _):
        kappa = contact_force(params, cfg, length, g_j) * beta * dt**2 / delta
        w = jnp.concatenate([one, one, kappa / (1 + kappa), one])
        comp = jnp.ones(4 * k)
        if rows.G.shape[0] > 4 * k:  # an equaliser's rows keep their weights and compliances
            w = jnp.concatenate([w, rows.weights[4 * k :]])
            comp = jnp.concatenate([comp, rows.compliance[4 * k :]])
        blended = rows._replace(b=rows.b.at[att].set(g_j + delta), weights=w, compliance=comp)
        A, lam = step_acceleration(system, blended, Qp, Vp, dt, beta, gamma, fac, load)
        return g_p + beta * dt**2 * (G @ A)[att], (A, lam)

    _, (A, lam) = jax.lax.scan(newton, g_p, None, length=cfg.contact_iterations)
    return A[-1], lam[-1]


def smooth_contact_system(params, cfg: SolverConfig, G, system, Q, length, mask):
    """System and row weights of a restart under the smooth law: the contact is a known force.

    Returns ``(system with F + G_att^T lambda(gap), weights (4k,))``; the attachment rows are
    then removed (weight 0). Other modes: the system unchanged and the mask's row weights.
    (An equaliser's rows are not included: the caller appends their weights.)
    """
    if cfg.slack != "smooth":
        return system, row_weights(mask)
    k = params.n_ropes
    force = contact_force(params, cfg, length, gaps(G, Q, k))
    return system._replace(F=system.F + G[2 * k : 3 * k].T @ force), row_weights(jnp.zeros_like(mask))
