"""The simulation driver: configuration, initial state, the scanned Newmark loop, results."""
from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from . import constraints as cons
from ._pytree import is_concrete
from .assembly import Layout, assemble, integral_basis
from .deviation import DriveDeviation
from .elements import FORMULATIONS
from .newmark import (Coefficients, algorithmic_acceleration, alpha_coefficients, alpha_predict, compliance,
                      consistent_acceleration, correct, newmark_coefficients, step_acceleration)
from .params import HoistParams

SLACK_MODES = ("hard", "smooth", "off")
INITIAL_STATES = ("static", "zero")
INTEGRATORS = ("newmark", "generalized_alpha")
RECORD_MODES = ("point", "mean")


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static solver choices (hashable; changing one recompiles).

    n_elements: elements per rope (n >= 1). dt [s]: time step. t_end [s]: simulated time
    (None: the profile's ``duration``). record_every: steps between recorded samples.
    slack: "hard" (the paper's 0/1 switching with a plastic re-tightening impact),
    "smooth" (a smooth tension-only contact, for gradients) or "off" (always tight).
    temperature [-]: width of the smooth contact, delta = temperature * (static stretch of one
    element) = temperature * (m_c g / k) (l / n) / Qa; the contact force is
    (m_c g / k) exp(-gap / delta). Smaller is closer to "hard" (and stiffer).
    contact_iterations: Newton iterations per step on the smooth contact law.
    beta, gamma: Newmark parameters (default average acceleration 1/4, 1/2); used by
    integrator "newmark" only.
    integrator: "newmark" (Newmark-beta with beta, gamma; the default) or "generalized_alpha"
    (Chung-Hulbert 1993, second order with high-frequency dissipation set by rho_inf; its
    alpha_m = (2 rho - 1)/(rho + 1), alpha_f = rho/(rho + 1), gamma = 1/2 - alpha_m + alpha_f,
    beta = (1 - alpha_m + alpha_f)^2 / 4 override beta and gamma; see jaxhoist.newmark). Both
    use the matrices at t_{n+1} and enforce the constraints exactly at t_{n+1}.
    rho_inf [-]: spectral radius at infinity of "generalized_alpha", in [0, 1]: 1 is
    average-acceleration Newmark (no dissipation, reproduced to round-off), smaller damps the
    unresolved high-frequency modes more (0: annihilated in one step) at slightly more
    low-frequency error.
    record: "point" (each sample is the state at that step) or "mean" (each sample after t = 0
    is the mean over the record_every steps t_{j-r+1} .. t_j of the interval ending at its time
    t_j: a box filter against aliasing of unresolved modes; t and length stay those of t_j
    (length: mean), slack = any step slack, valid = all steps valid, constraint_residual =
    the interval's maximum; the t = 0 sample is the initial state).
    initial: "static" (static equilibrium at t = 0) or "zero" (the paper's literal Q = 0).
    formulation: "paper" (the Appendix matrices verbatim, MODEL.md section 3) or "consistent"
    (Galerkin weak form of the strong form with Kelvin-Voigt damping on the material strain
    rate, docs/formulation.md). Conveyance, constraints, slack and time stepping are shared.
    """

    n_elements: int = 5
    dt: float = 1e-3
    t_end: Optional[float] = None
    record_every: int = 10
    slack: str = "hard"
    temperature: float = 0.01
    contact_iterations: int = 4
    beta: float = 0.25
    gamma: float = 0.5
    initial: str = "static"
    formulation: str = "paper"
    integrator: str = "newmark"
    rho_inf: float = 1.0
    record: str = "point"

    def __post_init__(self):
        def bad(name, rule):
            raise ValueError(f"SolverConfig.{name} = {getattr(self, name)!r} is invalid; it must be {rule}")

        if not _is_int(self.n_elements) or self.n_elements < 1:
            bad("n_elements", "an integer >= 1")
        if not _is_pos(self.dt):
            bad("dt", "a finite number > 0 [s]")
        if self.t_end is not None and not _is_pos(self.t_end):
            bad("t_end", "None or a finite number > 0 [s]")
        if not _is_int(self.record_every) or self.record_every < 1:
            bad("record_every", "an integer >= 1")
        if self.slack not in SLACK_MODES:
            bad("slack", f"one of {SLACK_MODES}")
        if not _is_pos(self.temperature):
            bad("temperature", "a finite number > 0")
        if not _is_int(self.contact_iterations) or self.contact_iterations < 1:
            bad("contact_iterations", "an integer >= 1")
        if not (isinstance(self.beta, (int, float)) and 0 < self.beta <= 0.5):
            bad("beta", "in (0, 0.5]")
        if not (isinstance(self.gamma, (int, float)) and 0 < self.gamma <= 1.0):
            bad("gamma", "in (0, 1]")
        if self.initial not in INITIAL_STATES:
            bad("initial", f"one of {INITIAL_STATES}")
        if self.formulation not in FORMULATIONS:
            bad("formulation", f"one of {FORMULATIONS}")
        if self.integrator not in INTEGRATORS:
            bad("integrator", f"one of {INTEGRATORS}")
        if not (isinstance(self.rho_inf, (int, float, np.floating, np.integer)) and not isinstance(self.rho_inf, bool)
                and 0.0 <= self.rho_inf <= 1.0):
            bad("rho_inf", "a number in [0, 1]")
        if self.record not in RECORD_MODES:
            bad("record", f"one of {RECORD_MODES}")

    def replace(self, **changes) -> "SolverConfig":
        return dataclasses.replace(self, **changes)


def _is_int(x):
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _is_pos(x):
    return isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def coefficients(cfg: SolverConfig) -> Coefficients:
    """The integrator constants of ``cfg`` (alpha_m, alpha_f, beta, gamma; beta_eff, gamma_eff)."""
    if cfg.integrator == "generalized_alpha":
        return alpha_coefficients(cfg.rho_inf)
    return newmark_coefficients(cfg.beta, cfg.gamma)


class Result(NamedTuple):
    """Recorded response; ``steps`` = recorded samples (t = 0 included). SI units.

    t, length: ``(steps,)`` [s], [m].
    tension_bottom, tension_top: ``(steps, k)`` [N], total (static + dynamic) tension at
      x = l (eqs. 4, 6, from the strain) and at x = 0 (reaction of the upper-end constraint).
    torque_bottom, torque_top: ``(steps, k)`` [N m], likewise (eqs. 5, 7; reaction at x = 0).
    conveyance_disp: ``(steps, 3)`` u_c [m], theta_c [rad], phi_c [rad] (dynamic, from the
      static state); conveyance_acc: their second derivatives [m/s^2, rad/s^2]. d2u_c/dt2 is
      relative to the hoisting motion: the absolute acceleration is a(t) + d2u_c/dt2. These
      are the true accelerations (the equation of motion holds at t with them), also under
      "generalized_alpha", whose algorithmic acceleration is carried separately (State.A_alg).
    slack: ``(steps, k)`` bool, attachment inactive (mask < 1/2). mask: ``(steps, k)``.
    deviation: ``(steps, k)`` [m] upper-end displacement e_i(t).
    constraint_residual: ``(steps,)`` max |G Q - b| over the active rows [m or rad].
    valid: ``(steps,)`` bool, the state is finite and every tension within the physical bound
      (1000 x the largest static tension); see ``status`` and ``first_bad_time``.
    """

    t: jnp.ndarray
    length: jnp.ndarray
    tension_bottom: jnp.ndarray
    tension_top: jnp.ndarray
    torque_top: jnp.ndarray
    torque_bottom: jnp.ndarray
    conveyance_disp: jnp.ndarray
    conveyance_acc: jnp.ndarray
    slack: jnp.ndarray
    mask: jnp.ndarray
    deviation: jnp.ndarray
    constraint_residual: jnp.ndarray
    valid: jnp.ndarray

    @property
    def status(self):
        """0 when every sample is trustworthy, 1 when the run diverged (shape: batch axes)."""
        return jnp.where(jnp.all(self.valid, axis=-1), 0, 1)

    @property
    def first_bad_time(self):
        """Time [s] of the first untrustworthy sample; NaN when the run is valid throughout."""
        bad = ~self.valid
        t_bad = jnp.take_along_axis(self.t, jnp.argmax(bad, axis=-1)[..., None], axis=-1)[..., 0]
        return jnp.where(jnp.any(bad, axis=-1), t_bad, jnp.nan)


class State(NamedTuple):
    """Scan carry: step index, Q, Q', Q'' ``(D,)``, multipliers ``(4k,)``, mask ``(k,)``.

    A is the true acceleration Q''(t_n); A_alg the algorithmic acceleration a_n of the
    generalized-alpha updates (jaxhoist.newmark), equal to A for Newmark and after restarts.
    """

    i: jnp.ndarray
    Q: jnp.ndarray
    V: jnp.ndarray
    A: jnp.ndarray
    lam: jnp.ndarray
    mask: jnp.ndarray
    A_alg: jnp.ndarray


class _Frame(NamedTuple):
    length: jnp.ndarray
    system: tuple
    b: jnp.ndarray
    db: jnp.ndarray
    ddb: jnp.ndarray
    e: jnp.ndarray
    comp: jnp.ndarray


class _Ctx(NamedTuple):
    """Per-run constants: DOF layout (static), constraint matrix G, integral basis, and the
    name of the vmapped batch axis when the run is one design of a batch (static, or None)."""

    layout: Layout
    G: jnp.ndarray
    basis: dict
    batch_axis: Optional[str] = None


def _any_design(pred, ctx: _Ctx):
    """Predicate for a ``lax.cond`` whose branch is rarely needed (restarts, impacts).

    Under ``vmap`` a batched predicate turns the cond into a select that evaluates the
    rare branch at every step for every design. Inside a batch with a named axis
    (``ctx.batch_axis``, as ``jaxhoist.sweep`` runs it) the predicate becomes "any design
    needs it" (a ``psum`` over the axis: unbatched), so the cond stays a branch; the branch
    itself then applies per design with ``where`` on ``pred``.
    """
    if ctx.batch_axis is None:
        return pred
    return jax.lax.psum(pred.astype(jnp.int32), ctx.batch_axis) > 0


def _frame(params, profile, dev, cfg, ctx, t, side):
    """Everything time-dependent at ``t``: matrices, constraint right-hand sides."""
    l, v, a = profile.kinematics(t, side)
    e, de, dde = dev.displacement(l, v, a, profile.l0, params.R)
    stiff = cons.link_stiffness(params, l, cfg.n_elements)
    comp = jnp.concatenate([jnp.ones(2 * params.n_ropes), compliance(stiff, cfg.dt, coefficients(cfg).beta_eff),
                            jnp.ones(params.n_ropes)])
    return _Frame(l, assemble(params, l, v, a, cfg.n_elements, ctx.basis, cfg.formulation), cons.rhs(e), cons.rhs(de),
                  cons.rhs(dde), e, comp)


def _bottom_strains(Q, layout, length):
    """Strain eps = u_x and twist phi = theta_x at x = l of every rope, each ``(k,)``."""
    n = layout.n
    dN1 = jnp.array([1.0, -4.0, 3.0]) * n / length  # N_x at s = 1
    ropes = jnp.arange(layout.k)[:, None]
    nodes = 2 * n - 2 + jnp.arange(3)[None, :]
    return Q[layout.u(ropes, nodes)] @ dN1, Q[layout.theta(ropes, nodes)] @ dN1


def _bottom_loads(params, Q, layout, length):
    """Tension [N] (eqs. 4, 6) and torque [N m] (eqs. 5, 7) at x = l, each ``(k,)``."""
    eps, phi = _bottom_strains(Q, layout, length)
    T0 = params.m_c * params.g / params.n_ropes
    return T0 + params.Qa * eps + params.Qb * phi, T0 * params.Qc / params.Qa + params.Qc * eps + params.Qd * phi


def _gaps(G, Q, k):
    """Attachment gaps u_{i,2n} - u_c - s_i d phi_c [m], ``(k,)`` (> 0: excess rope)."""
    return (G @ Q)[2 * k: 3 * k]


def _new_mask(params, cfg, layout, G, Q, mask, length):
    """Mask after a step. hard: tight -> slack when T(l) < 0, slack -> tight when gap <= 0."""
    k = layout.k
    T, _ = _bottom_loads(params, Q, layout, length)
    gap = _gaps(G, Q, k)
    if cfg.slack == "off":
        return jnp.ones_like(mask)
    if cfg.slack == "hard":
        return jnp.where(mask > 0.5, T >= 0.0, gap <= 0.0).astype(mask.dtype)
    # smooth: the contact force relative to 1% of the static load (1/2 at that force).
    force = _contact_force(params, cfg, length, gap)
    return force / (force + 0.01 * params.m_c * params.g / k)


def _contact_length(params, cfg, length):
    """Width delta [m] of the smooth contact, ``(k,)``: temperature x static element stretch."""
    T_ref = params.m_c * params.g / params.n_ropes
    return cfg.temperature * T_ref * (length / cfg.n_elements) / params.Qa


def _contact_force(params, cfg, length, gap):
    """Smooth tension-only contact law lambda(gap) = (m_c g / k) exp(-gap / delta) [N], ``(k,)``.

    Equal to the static load at gap = 0 (so the static state is an equilibrium of it), -> 0
    when the rope end hangs free (gap >> delta), rigid as delta -> 0.
    """
    T_ref = params.m_c * params.g / params.n_ropes
    return T_ref * jnp.exp(jnp.minimum(-gap / _contact_length(params, cfg, length), 50.0))


def _smooth_step(params, cfg, ctx, fr, Qp, Vp):
    layout, G = ctx.layout, ctx.G
    """Newmark step with the smooth contact law, by Newton iterations on the rope-end gaps.

    Each iteration linearises lambda(g) about the current gaps g_j: the attachment row reads
    lambda + kappa G A = lambda_j (1 + (g_j - g_p) / delta), kappa = lambda_j beta dt^2 / delta,
    written as a blended row with weight kappa / (1 + kappa) (0 when the rope is slack).
    beta, gamma are the effective beta', gamma' (Qp, Vp: the predictors of alpha_predict).
    """
    co = coefficients(cfg)
    k, dt, beta, gamma = layout.k, cfg.dt, co.beta_eff, co.gamma_eff
    att = slice(2 * k, 3 * k)
    delta = _contact_length(params, cfg, fr.length)
    g_p = (G @ Qp)[att]
    one = jnp.ones(k)

    def newton(g_j, _):
        kappa = _contact_force(params, cfg, fr.length, g_j) * beta * dt**2 / delta
        w = jnp.concatenate([one, one, kappa / (1 + kappa), one])
        target = fr.b.at[att].set(g_j + delta)
        A, lam = step_acceleration(fr.system, G, target, w, jnp.ones(4 * k), Qp, Vp, dt, beta, gamma)
        return g_p + beta * dt**2 * (G @ A)[att], (A, lam)

    _, (A, lam) = jax.lax.scan(newton, g_p, None, length=cfg.contact_iterations)
    return A[-1], lam[-1]


def _consistent(params, cfg, ctx, fr, Q, V, mask):
    layout, G = ctx.layout, ctx.G
    """Consistent accelerations at (Q, V); the smooth contact enters as a known force."""
    w = cons.row_weights(mask)
    system = fr.system
    if cfg.slack == "smooth":
        k = layout.k
        force = _contact_force(params, cfg, fr.length, _gaps(G, Q, k))
        system = system._replace(F=system.F + G[2 * k:3 * k].T @ force)
        w = cons.row_weights(jnp.zeros_like(mask))
    return consistent_acceleration(system, G, fr.b, fr.ddb, w, fr.comp, Q, V, cfg.dt, coefficients(cfg).beta_eff)


def _step(params, profile, dev, cfg, ctx, state: State) -> State:
    layout, G = ctx.layout, ctx.G
    """One constrained step t_n -> t_{n+1} (Newmark or generalized-alpha, matrices at t_{n+1}),
    mask update, impact and restarts."""
    co = coefficients(cfg)
    dt, beta, gamma = cfg.dt, co.beta_eff, co.gamma_eff
    t1 = (state.i + 1) * dt
    fr = _frame(params, profile, dev, cfg, ctx, t1, -1)  # left limit: a(t) over this step
    Qp, Vp = alpha_predict(state.Q, state.V, state.A, state.A_alg, dt, co)
    if cfg.slack == "smooth":
        A1, lam = _smooth_step(params, cfg, ctx, fr, Qp, Vp)
    else:
        w = cons.row_weights(state.mask)
        A1, lam = step_acceleration(fr.system, G, fr.b, w, fr.comp, Qp, Vp, dt, beta, gamma)
    Q1, V1 = correct(Qp, Vp, A1, dt, beta, gamma)
    A_alg1 = algorithmic_acceleration(state.A, state.A_alg, A1, co)

    mask = _new_mask(params, cfg, layout, G, Q1, state.mask, fr.length)
    w1 = cons.row_weights(mask)
    if cfg.slack == "hard":
        # Plastic impact at re-attachment: project positions and velocities onto the
        # active constraints with the mass metric (momentum-conserving), MODEL.md section 5.
        reattach = jnp.any(mask > state.mask)

        def impact(QV):
            # Rare (re-attachments only): a dense solve keeps the compiled program small.
            M = fr.system.M.dense()
            new = jax.vmap(lambda x, target: cons.project(M, G, w1, x, target)[0])(
                jnp.stack(QV), jnp.stack([fr.b, fr.db]))
            return jnp.where(reattach, new[0], QV[0]), jnp.where(reattach, new[1], QV[1])

        Q1, V1 = jax.lax.cond(_any_design(reattach, ctx), impact, lambda QV: QV, (Q1, V1))
        changed = jnp.any(mask != state.mask)
    else:
        changed = jnp.asarray(False)

    _, _, a_left = profile.kinematics(t1, -1)
    _, _, a_right = profile.kinematics(t1, +1)
    restart = changed | (a_left != a_right)

    def restart_fn(_):
        fr_r = _frame(params, profile, dev, cfg, ctx, t1, +1)
        # Rare (jumps of a(t), slack changes): a dense solve keeps the compiled program small.
        fr_r = fr_r._replace(system=fr_r.system._replace(M=fr_r.system.M.dense()))
        A_r, lam_r = _consistent(params, cfg, ctx, fr_r, Q1, V1, mask)
        # A restart resets the algorithmic acceleration too.
        return jnp.where(restart, A_r, A1), jnp.where(restart, A_r, A_alg1), jnp.where(restart, lam_r, lam)

    A1, A_alg1, lam = jax.lax.cond(_any_design(restart, ctx), restart_fn, lambda _: (A1, A_alg1, lam), None)
    return State(state.i + 1, Q1, V1, A1, lam, mask, A_alg1)


def _record(params, profile, dev, cfg, ctx, state: State) -> Result:
    layout, G = ctx.layout, ctx.G
    """Outputs of one state (no extra solves: reactions come from the stored multipliers)."""
    k = layout.k
    t = state.i * cfg.dt
    l, v, a = profile.kinematics(t)
    e, _, _ = dev.displacement(l, v, a, profile.l0, params.R)
    T_b, M_b = _bottom_loads(params, state.Q, layout, l)
    c = layout.conveyance
    # Smooth contact rows are compliant by design: only exact rows count.
    w = cons.row_weights(jnp.zeros_like(state.mask) if cfg.slack == "smooth" else state.mask)
    resid = jnp.max(jnp.where(w > 0.5, jnp.abs(G @ state.Q - cons.rhs(e)), 0.0))
    finite = jnp.all(jnp.isfinite(jnp.concatenate([state.Q, state.V, state.A, state.lam])))
    bound = 1e3 * (params.m_c * params.g / k + jnp.max(params.rho) * params.g * l)
    within = jnp.all(jnp.abs(T_b) < bound) & jnp.all(jnp.abs(state.lam[:k]) < bound)
    return Result(t=t, length=l, tension_bottom=T_b, tension_top=-state.lam[:k],
                  torque_top=-state.lam[k:2 * k], torque_bottom=M_b,
                  conveyance_disp=state.Q[c:c + 3], conveyance_acc=state.A[c:c + 3],
                  slack=state.mask < 0.5, mask=state.mask, deviation=e, constraint_residual=resid,
                  valid=finite & within)


def _initial_state(params, profile, dev, cfg, ctx) -> State:
    layout, G = ctx.layout, ctx.G
    """Static equilibrium (or Q = 0) at t = 0, then consistent accelerations at t = 0+."""
    k = params.n_ropes
    mask = jnp.ones((k,))
    w = cons.row_weights(mask)
    fr = _frame(params, profile, dev, cfg, ctx, 0.0, +1)
    D = layout.size
    # Solved once, with dense pivoted LU: K alone is far less well conditioned than the step's
    # M + gamma dt C + beta dt^2 K, and one-off dense solves keep the compiled program small.
    M = fr.system.M.dense()
    if cfg.initial == "static":
        # K(l0, v = 0, a = 0) Q = F(...) + G^T lambda with all constraints exact.
        l0, _, _ = profile.kinematics(0.0)
        st = assemble(params, l0, 0.0, 0.0, cfg.n_elements, ctx.basis, cfg.formulation)
        Q, _ = cons.solve_kkt(st.K.dense(), st.F, G, w, jnp.ones(4 * k), fr.b)
    else:
        Q, _ = cons.project(M, G, w, jnp.zeros(D), fr.b)
    V, _ = cons.project(M, G, w, jnp.zeros(D), fr.db)
    A, lam = _consistent(params, cfg, ctx, fr._replace(system=fr.system._replace(M=M)), Q, V, mask)
    return State(jnp.asarray(0, dtype=jnp.int64), Q, V, A, lam, mask, A)


def _prepare(params, dev, cfg, batch_axis=None):
    layout = Layout(params.n_ropes, cfg.n_elements)
    ctx = _Ctx(layout, cons.matrix(params, layout), integral_basis(cfg.n_elements), batch_axis)
    return ctx, dev.for_ropes(params.n_ropes)


def _start_impl(params, profile, dev, cfg):
    ctx, dev = _prepare(params, dev, cfg)
    state = _initial_state(params, profile, dev, cfg, ctx)
    return state, _record(params, profile, dev, cfg, ctx, state)


_start = jax.jit(_start_impl, static_argnames=("cfg",))


def _segment_length(n: int) -> int:
    """The divisor of ``n`` closest to sqrt(n) (records per checkpointed segment)."""
    divisors = [d for d in range(1, int(math.isqrt(n)) + 1) if n % d == 0] or [1]
    return divisors[-1]


def _advance_impl(params, profile, dev, cfg, state, n_records, batch_axis=None):
    """Advance ``n_records`` recording intervals; returns the final state and the records.

    Nested, checkpointed scans: segments of ~sqrt(n_records) records, each record being
    ``record_every`` steps. Forward runs are unaffected; reverse-mode differentiation stores
    only the states at segment and record boundaries and recomputes the steps in between,
    so its memory grows like sqrt(number of records) instead of the number of steps.
    ``batch_axis``: the vmap axis name when this is one design of a batch (see ``_any_design``).
    With ``cfg.record == "mean"`` the outputs of every step are accumulated inside the
    (checkpointed) record interval and reduced by :func:`_reduce_interval`.
    """
    ctx, dev = _prepare(params, dev, cfg, batch_axis)

    @jax.checkpoint
    def steps(s):
        return jax.lax.scan(lambda c, _: (_step(params, profile, dev, cfg, ctx, c), None), s, None,
                            length=cfg.record_every)[0]

    @jax.checkpoint
    def mean_steps(s):
        def body(carry, _):
            c, acc = carry
            c = _step(params, profile, dev, cfg, ctx, c)
            return (c, _accumulate(acc, _record(params, profile, dev, cfg, ctx, c))), None

        zero = _accumulator(jax.eval_shape(lambda: _record(params, profile, dev, cfg, ctx, s)))
        (s, acc), _ = jax.lax.scan(body, (s, zero), None, length=cfg.record_every)
        return s, _reduce_interval(acc, cfg.record_every)

    def one_record(s, _):
        if cfg.record == "mean":
            return mean_steps(s)
        s = steps(s)
        return s, _record(params, profile, dev, cfg, ctx, s)

    seg = _segment_length(n_records)

    @jax.checkpoint
    def segment(s, _):
        return jax.lax.scan(one_record, s, None, length=seg)

    state, recs = jax.lax.scan(segment, state, None, length=n_records // seg)
    return state, jax.tree_util.tree_map(lambda x: x.reshape((n_records,) + x.shape[2:]), recs)


_advance = jax.jit(_advance_impl, static_argnames=("cfg", "n_records"))

# How record="mean" reduces each Result field over an interval (all others: the mean).
_INTERVAL_RULES = {"t": "last", "constraint_residual": "max", "slack": "any", "valid": "all"}


def _accumulator(shapes: Result) -> Result:
    """The neutral start of :func:`_accumulate` for records of the given shapes."""
    start = {"any": False, "all": True}
    return Result(**{name: jnp.full(x.shape, start.get(_INTERVAL_RULES.get(name), 0), x.dtype)
                     for name, x in shapes._asdict().items()})


def _accumulate(acc: Result, rec: Result) -> Result:
    """Fold one step's record into the interval accumulator (sums, last t, max, any, all)."""
    ops = {"last": lambda a, r: r, "max": jnp.maximum, "any": jnp.logical_or, "all": jnp.logical_and}
    return Result(**{name: ops.get(_INTERVAL_RULES.get(name), jnp.add)(a, r)
                     for name, a, r in zip(Result._fields, acc, rec)})


def _reduce_interval(acc: Result, steps: int) -> Result:
    """Divide the summed fields by the number of steps of the interval."""
    return Result(**{name: a if name in _INTERVAL_RULES else a / steps for name, a in zip(Result._fields, acc)})


def _run_impl(params, profile, dev, cfg, n_records, batch_axis=None):
    state, rec0 = _start_impl(params, profile, dev, cfg)
    _, recs = _advance_impl(params, profile, dev, cfg, state, n_records, batch_axis)
    return _concat(rec0, recs)


_run = jax.jit(_run_impl, static_argnames=("cfg", "n_records"))


def _concat(rec0, recs):
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b], axis=0), rec0, recs)


def n_records(profile, cfg: SolverConfig) -> int:
    """Number of recorded intervals (samples minus one) for ``profile`` under ``cfg``."""
    t_end = cfg.t_end
    if t_end is None:
        if not is_concrete(profile):
            raise ValueError("SolverConfig.t_end must be given when the profile is traced (under jit/vmap)")
        with jax.ensure_compile_time_eval():  # concrete leaves: evaluate now, even inside a trace
            t_end = float(profile.duration)
    steps = t_end / cfg.dt
    n_steps = int(round(steps))
    if abs(steps - n_steps) > 1e-6 * max(1.0, steps):
        raise ValueError(f"SolverConfig.t_end = {t_end:g} s is not a whole number of steps of dt = {cfg.dt:g} s")
    if n_steps % cfg.record_every:
        raise ValueError(f"the {n_steps} steps of t_end = {t_end:g} s are not a multiple of "
                         f"SolverConfig.record_every = {cfg.record_every}")
    return n_steps // cfg.record_every


def _check_inputs(params, profile, dev, cfg):
    if not isinstance(params, HoistParams):
        raise TypeError(f"params must be a HoistParams, got {type(params).__name__}")
    if not isinstance(dev, DriveDeviation):
        raise TypeError(f"deviation must be a DriveDeviation, got {type(dev).__name__}")
    if not isinstance(cfg, SolverConfig):
        raise TypeError(f"config must be a SolverConfig, got {type(cfg).__name__}")
    if not hasattr(profile, "kinematics"):
        raise TypeError(f"profile must be a TrapezoidalProfile or ConstantLength, got {type(profile).__name__}")
    dev.for_ropes(params.n_ropes)  # shape errors now, not inside the trace
    if is_concrete(profile):
        with jax.ensure_compile_time_eval():
            jump_times = np.asarray(profile.jump_times)
        jumps = jump_times / cfg.dt
        if np.any(np.abs(jumps - np.round(jumps)) > 1e-6):
            warnings.warn(f"jumps of a(t) at t = {jump_times.round(6).tolist()} s are not on the "
                          f"dt = {cfg.dt:g} s grid; the integrator restarts only at grid-aligned jumps, so the "
                          "time error is first order near them", stacklevel=3)


def simulate(params: HoistParams, profile, deviation: DriveDeviation, config: SolverConfig = SolverConfig(),
             *, progress: bool = False) -> Result:
    """Simulate the hoist over ``config.t_end`` (default: the whole profile).

    Pure and jit/vmap/grad friendly (config is static). With ``progress=True`` (concrete
    inputs only) the run is split into chunks that reuse one compiled function and a
    progress line is printed to stderr. Raises ``FloatingPointError`` when a concrete run
    diverges (non-finite state or tensions beyond 1000 x the static load), naming the first
    bad time; inside ``jit`` it cannot raise, so check ``Result.status`` / ``first_bad_time``.
    """
    _check_inputs(params, profile, deviation, config)
    n_rec = n_records(profile, config)
    concrete = is_concrete((params, profile, deviation))
    if progress and concrete:
        res = _run_chunked(params, profile, deviation, config, n_rec)
    else:
        res = _run(params, profile, deviation, config, n_rec)
    if concrete:
        _check_finite(res)
    return res


def _run_chunked(params, profile, dev, cfg, n_rec, chunks=20):
    size = max(1, math.ceil(n_rec / chunks))
    state, rec0 = _start(params, profile, dev, cfg)
    parts, done, t0 = [], 0, time.perf_counter()
    while done < n_rec:
        m = min(size, n_rec - done)
        state, recs = _advance(params, profile, dev, cfg, state, m)
        jax.block_until_ready(recs)
        parts.append(recs)
        done += m
        frac = done / n_rec
        sys.stderr.write(f"\rsimulating: {100 * frac:5.1f}%  t = {done * cfg.record_every * cfg.dt:8.2f} s"
                         f"  elapsed {time.perf_counter() - t0:6.1f} s")
        sys.stderr.flush()
    sys.stderr.write("\n")
    recs = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0), *parts)
    return _concat(rec0, recs)


def _check_finite(res: Result):
    """Raise ``FloatingPointError`` naming the first untrustworthy time of a concrete result."""
    bad = ~np.asarray(res.valid)
    for name, value in res._asdict().items():
        arr = np.asarray(value)
        if arr.dtype.kind == "f":
            bad |= ~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)
    if bad.any():
        t_bad = float(np.asarray(res.t)[np.argmax(bad)])
        raise FloatingPointError(f"simulation diverged at t = {t_bad:.6g} s (non-finite state or tension "
                                 "beyond 1000 x the static load)")
