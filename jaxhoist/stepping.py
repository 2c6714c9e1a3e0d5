"""One time step of the constrained system: restarts, impacts and sub-steps at jumps (its
time-dependent inputs, frames and plans, are `jaxhoist.frames`).

A grid step t_n -> t_{n+1} is one Newmark (or generalized-alpha) step with the matrices at
t_{n+1}, followed by the mask update of `jaxhoist.contact`, the plastic impact at
re-attachment (docs/model.md, "Slack ropes") and a restart (consistent accelerations) where
the mask changed or a(t) jumps. When a jump of a(t) falls strictly inside a grid step, the
step is split at it: a shortened step lands on the jump, the integrator restarts there with
the new acceleration, and a second sub-step returns to the grid, so off-grid jumps are exact.
With a tension equaliser (docs/equaliser.md) the end stops of its cylinders switch like the
slack mask: a stop that engages is a plastic impact (the same projection), and every change
of the stop mask restarts the integrator.
Time is not part of the state: it is passed in by the driver, so that under ``vmap`` all that
depends on time alone (kinematics, matrices) stays unbatched when the designs share it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import constraints as cons
from . import equaliser as eqm
from .assembly import assemble
from .contact import new_mask, smooth_contact_system, smooth_step
from .frames import JUMP_TOLERANCE, Context, Frame, Plan, any_design, frame, jumps_at, plan, state_rows
from .kkt import factor, project, solve_kkt
from .newmark import (
    algorithmic_acceleration,
    alpha_predict,
    consistent_acceleration,
    correct,
    dynamic_load,
    step_acceleration,
)
from .recording import record
from .result import Result
from .solver import SolverConfig, coefficients


class State(NamedTuple):
    """Scan carry of one design.

    Attributes:
        Q, V, A: Displacements, velocities, true accelerations ``(D,)``.
        lam: Multipliers ``(4k,)`` [N, N m] (``(5k + 1,)`` with an equaliser: then the circuit
            pressure [Pa] and the stop reactions [N]).
        mask: Attachment mask ``(k,)``.
        A_alg: Algorithmic acceleration of generalized-alpha ``(D,)`` (A for Newmark and
            after restarts).
        stop: Equaliser stop mask ``(k,)`` in {-1, 0, +1} (cylinder i at its lower stop,
            free, at its upper stop); None without an equaliser.
    """

    Q: jnp.ndarray
    V: jnp.ndarray
    A: jnp.ndarray
    lam: jnp.ndarray
    mask: jnp.ndarray
    A_alg: jnp.ndarray
    stop: jnp.ndarray | None = None


def restart_accelerations(
    params, cfg: SolverConfig, ctx: Context, fr: Frame, Q, V, mask, dt, mass_factor=None, stop=None
):
    """Accelerations and multipliers consistent with (Q, V) at the frame's instant.

    ``mass_factor``: the `jaxhoist.kkt.KKTFactor` of the frame's M (None: formed here).
    ``stop``: the equaliser's stop mask ``(k,)`` (None without an equaliser).
    """
    system, w = smooth_contact_system(params, cfg, ctx.G, fr.system, Q, fr.length, mask)
    if stop is not None:
        w = jnp.concatenate([w, eqm.extra_weights(params, stop)])
    rows = cons.ConstraintRows(ctx.G, cons.state_targets(params, fr.b, stop), w, fr.comp)
    fac = factor(fr.system.M) if mass_factor is None else mass_factor
    return consistent_acceleration(system, rows, fr.ddb, Q, V, dt, coefficients(cfg).beta_eff, fac)


def substep(
    params, profile, dev, cfg: SolverConfig, ctx: Context, state: State, t1, dt, fr: Frame | None = None, jump=None
) -> State:
    """One constrained step of length ``dt`` [s] ending at ``t1`` [s]: step, masks, impact, restart.

    ``fr``, ``jump``: the step's `Frame` (left limit at ``t1``, factored) and whether
    a(t) jumps at ``t1``, when already computed (`Plan`); None: computed here.
    """
    G = ctx.G
    co = coefficients(cfg)
    beta, gamma = co.beta_eff, co.gamma_eff
    if fr is None:
        fr = frame(params, profile, dev, cfg, ctx, t1, dt, -1)  # left limit: a(t) over this step
    if jump is None:
        jump = jumps_at(profile, t1)
    Qp, Vp = alpha_predict(state.Q, state.V, state.A, state.A_alg, dt, co)
    rows = state_rows(params, ctx, fr, state.mask, state.stop)
    load = dynamic_load(fr.system, Vp, Qp, fr.ck)
    if cfg.slack == "smooth":
        A1, lam = smooth_step(params, cfg, G, fr.system, rows, fr.length, Qp, Vp, dt, fr.factor, load)
    else:
        A1, lam = step_acceleration(fr.system, rows, Qp, Vp, dt, beta, gamma, fr.factor, load)
    Q1, V1 = correct(Qp, Vp, A1, dt, beta, gamma)
    A_alg1 = algorithmic_acceleration(state.A, state.A_alg, A1, co)

    mask = new_mask(params, cfg, ctx.layout, G, Q1, state.mask, fr.length)
    hard = cfg.slack == "hard"
    reattach = jnp.any(mask > state.mask) if hard else jnp.asarray(False)
    restart = jnp.any(mask != state.mask) | jump if hard else jump
    stop = state.stop
    if stop is not None:
        # The equaliser's stop law, on the step's piston positions and the stop reactions over
        # the step, (nu_n + nu_{n+1}) / 2: a constraint multiplier of the Newmark family can
        # alternate at the Nyquist frequency (against the stiff smooth contact), its two-step
        # mean does not. A stop's contact is a plastic impact; every change restarts.
        k = params.n_ropes
        nu = 0.5 * (state.lam[4 * k + 1 :] + lam[4 * k + 1 :])
        stop = eqm.new_stops(params, Q1[ctx.layout.piston(jnp.arange(k))], state.stop, nu)
        reattach = reattach | jnp.any((stop != 0.0) & (state.stop == 0.0))
        restart = restart | jnp.any(stop != state.stop)

    def rare(_):
        # Re-attachments, slack changes, jumps of a(t): one branch, one factorisation of M
        # (the mass depends on l only: the same at both limits of a(t)). The structured solve,
        # not a dense LU: under vmap a batched LAPACK call inside the loop can deadlock XLA's
        # CPU thread pool; the factor is unbatched when the designs share parameters.
        fr_r = frame(params, profile, dev, cfg, ctx, t1, dt, +1, factored=False)
        mass = factor(fr_r.system.M)
        Qr, Vr = Q1, V1
        if hard and stop is None:
            # Plastic impact at re-attachment: project positions and velocities onto the active
            # constraints with the mass metric (momentum-conserving).
            w1 = cons.row_weights(mask)
            # Positions and velocities in one (vmapped) solve: one copy of it in the program.
            new = jax.vmap(lambda x, target: project(mass, G, w1, x, target)[0])(
                jnp.stack([Q1, V1]), jnp.stack([fr_r.b, fr_r.db])
            )
            Qr, Vr = jnp.where(reattach, new[0], Q1), jnp.where(reattach, new[1], V1)
        elif stop is not None:
            # The same impact at re-attachment and at a stop's contact (exact rows only).
            new = jax.vmap(lambda x, w, target: project(mass, G, w, x, target)[0])(
                jnp.stack([Q1, V1]),
                cons.impact_weights(params, mask, stop, cfg.slack == "smooth"),
                jnp.stack([cons.state_targets(params, fr_r.b, stop), fr_r.db]),
            )
            Qr, Vr = jnp.where(reattach, new[0], Q1), jnp.where(reattach, new[1], V1)
        A_r, lam_r = restart_accelerations(params, cfg, ctx, fr_r, Qr, Vr, mask, dt, mass, stop)
        # A restart resets the algorithmic acceleration too.
        return Qr, Vr, jnp.where(restart, A_r, A1), jnp.where(restart, A_r, A_alg1), jnp.where(restart, lam_r, lam)

    Q1, V1, A1, A_alg1, lam = jax.lax.cond(any_design(restart, ctx), rare, lambda _: (Q1, V1, A1, A_alg1, lam), None)
    return State(Q1, V1, A1, lam, mask, A_alg1, stop)


def step(params, profile, dev, cfg: SolverConfig, ctx: Context, state: State, i, pl: Plan | None = None) -> State:
    """Grid step ``i`` -> ``i + 1`` (t = i dt), split at every jump of a(t) strictly inside it.

    ``pl``: the step's `Plan` when computed ahead (`plan`); None: computed here.
    """
    dt = cfg.dt
    t0 = i * dt
    t1 = (i + 1) * dt
    jumps = ctx.jumps
    if pl is None:
        pl = plan(params, profile, dev, cfg, ctx, i)

    def plain(s):
        return substep(params, profile, dev, cfg, ctx, s, t1, dt, pl.frame, pl.jump)

    def split(s):
        # Sub-steps landing on each jump inside the step, then one back to the grid: a single
        # scan over the landing times (one compiled copy of the sub-step).
        ends = jnp.concatenate([jumps, jnp.reshape(t1, (1,))])
        last = jnp.arange(ends.shape[0]) == jumps.shape[0]

        def land(carry, x):
            s, tc = carry
            tj, final = x
            go = final | ((tj > tc + JUMP_TOLERANCE) & (tj < t1 - JUMP_TOLERANCE))
            # A harmless length where the sub-step is discarded (no inf / NaN in gradients).
            h = jnp.where(go, tj - tc, dt)
            landed = substep(params, profile, dev, cfg, ctx, s, jnp.where(go, tj, t1), h)
            s = jax.tree_util.tree_map(lambda new, old: jnp.where(go, new, old), landed, s)
            return (s, jnp.where(go, tj, tc)), None

        return jax.lax.scan(land, (s, t0), (ends, last))[0][0]

    if jumps.shape[0] == 0 or not ctx.split:
        return plain(state)
    return jax.lax.cond(any_design(pl.inside, ctx), split, plain, state)


def sample(params, profile, dev, cfg: SolverConfig, ctx: Context, state: State, t) -> Result:
    """The recorded outputs of ``state`` at time ``t`` [s]."""
    l, v, a = profile.kinematics(t)
    e, _, _ = dev.displacement(l, v, a, profile.start_length, params.R)
    return record(params, cfg, ctx.layout, ctx.G, state, t, l, e)


def initial_state(params, profile, dev, cfg: SolverConfig, ctx: Context) -> State:
    """Static equilibrium (or Q = 0) at t = 0, then consistent accelerations at t = 0+.

    All solves are structured (`jaxhoist.kkt`, no LAPACK anywhere in a run: a batched
    LAPACK LU under ``vmap`` can deadlock XLA's CPU thread pool). K alone, at the static start,
    is far less well conditioned than the step matrix: one step of iterative refinement brings
    the unpivoted solve to round-off (it then agrees with the dense pivoted LU to ~1e-13).
    """
    G = ctx.G
    k = params.n_ropes
    mask = jnp.ones((k,))
    stop = None if params.equaliser is None else jnp.zeros((k,))  # every cylinder free
    w = cons.state_weights(params, mask, stop)
    w_exact = cons.state_weights(params, mask, stop, exact_only=True)
    fr = frame(params, profile, dev, cfg, ctx, 0.0, cfg.dt, +1, factored=False)
    D = ctx.layout.size
    M = factor(fr.system.M)
    if cfg.initial == "static":
        # K(l0, v = 0, a = 0) Q = F(...) + G^T lambda with all constraints exact (a compressible
        # equaliser circuit: its volume row at the position-level compliance).
        l_start, _, _ = profile.kinematics(0.0)
        st = assemble(params, l_start, 0.0, 0.0, cfg.n_elements, ctx.basis, cfg.formulation)
        comp = jnp.ones(4 * k)
        if stop is not None:
            comp = jnp.concatenate([comp, eqm.extra_compliance(params, 1.0)])
        Q, _ = solve_kkt(st.K, st.F, cons.ConstraintRows(G, fr.b, w, comp), refine=1)
    else:
        Q, _ = project(M, G, w_exact, jnp.zeros(D), fr.b)
    V, _ = project(M, G, w_exact, jnp.zeros(D), fr.db)
    A, lam = restart_accelerations(params, cfg, ctx, fr, Q, V, mask, cfg.dt, M, stop)
    return State(Q, V, A, lam, mask, A, stop)
