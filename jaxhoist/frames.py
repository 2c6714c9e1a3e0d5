"""What a time step needs that does not depend on the state: the run's context, frames and plans.

A `Frame` holds everything time-dependent at one instant (kinematics, the rows' targets and
compliances, the system matrices and, factored, the step matrix); a `Plan` is the frame of a
grid step with its jump flags, computed ahead for groups of steps by `plans` (vectorised over
the steps). `Context` holds the per-run constants and the static choices of the compiled
program (batch axis, shared matrices, whether any step is split at a jump of a(t)). Under
``vmap`` over drive deviations all of it is unbatched: computed once for the whole batch.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import constraints as cons
from . import equaliser as eqm
from ._pytree import is_concrete
from .assembly import Layout, System, assemble, integral_basis, load_matrix, stacked_load_matrix
from .kkt import DENSE_ROPE_MAX, KKTFactor, factor
from .newmark import compliance, step_matrix
from .solver import SolverConfig, coefficients

#: Jumps of a(t) closer than this to a grid time [s] count as on the grid (the one-sided
#: limits of the profiles are taken this far from the jump).
JUMP_TOLERANCE = 1e-9


def steps_split(profile, dt: float, t_end: float) -> bool:
    """Whether a jump of a(t) in (0, ``t_end``) lies strictly inside a grid step of ``dt`` [s].

    A static choice of the compiled program: without such a jump the split branch of
    `step` is never taken, and leaving it out halves the program (and its compile
    time). Conservative: True for a traced profile, and for a jump within half the tolerance
    of the boundary between "on" and "inside" (taking the branch there is exact either way).
    """
    if not is_concrete(profile):
        return True
    with jax.ensure_compile_time_eval():  # concrete leaves: evaluate now, even inside a trace
        jumps = np.asarray(profile.jump_times, dtype=np.float64).ravel()
    jumps = jumps[(jumps > 0.0) & (jumps < t_end)]
    off_grid = np.abs(jumps - np.round(jumps / dt) * dt)
    return bool(np.any(off_grid > 0.5 * JUMP_TOLERANCE))


class Frame(NamedTuple):
    """Everything time-dependent at one instant: l [m], the system, the rows' b, db/dt,
    d2b/dt2 ``(4k,)`` (``(5k + 1,)`` with an equaliser, its stop targets 0: see
    `jaxhoist.constraints.state_targets`), the upper-end deviation e ``(k,)`` [m], the row compliances, and the
    `jaxhoist.kkt.KKTFactor` of the step matrix M + gamma' dt C + beta' dt^2 K and the
    rope blocks of the load in the `load_form` of the run (`load_blocks`: dense
    ``(k, 2N, 4N)``, stacked ``(k, n, 6, 12)``, or None) (both None when not asked for). They depend on
    parameters, l, v, a and dt only: under ``vmap`` over drive deviations they are unbatched,
    computed once for the whole batch."""

    length: jnp.ndarray
    system: System
    b: jnp.ndarray
    db: jnp.ndarray
    ddb: jnp.ndarray
    e: jnp.ndarray
    comp: jnp.ndarray
    factor: KKTFactor | None = None
    ck: jnp.ndarray | None = None


class Plan(NamedTuple):
    """What grid step i -> i + 1 needs that depends on time (and the design) but not on the
    state: computed ahead for several steps at once (`plan`, vectorised over steps by the
    driver), so assembly and factorisation run as a few large kernels instead of per step.

    Attributes:
        frame: `Frame` at t_{i+1} (left limit of a(t)), with the step factor.
        jump: a(t) jumps at t_{i+1} (the integrator restarts there).
        inside: A jump of a(t) lies strictly inside (t_i, t_{i+1}) (the step is split).
    """

    frame: Frame
    jump: jnp.ndarray
    inside: jnp.ndarray


class Context(NamedTuple):
    """Per-run constants: DOF layout (static), constraint matrix G ``(r, D)``, integral basis,
    the sorted jump times of a(t) ``(J,)`` [s], the name of the vmapped batch axis when the
    run is one design of a batch (static, or None), whether the designs of that batch share
    the system matrices (static: parameters unbatched; the step factor then also holds the
    explicit rope inverses, so that each design's solve is one GEMM across the batch), and
    whether a grid step may contain a jump of a(t) (static, `steps_split`)."""

    layout: Layout
    G: jnp.ndarray
    basis: dict
    jumps: jnp.ndarray
    batch_axis: str | None = None
    shared: bool = False
    split: bool = True


#: The forms of the step's load F - C V - K Q (`load_form`).
LOAD_FORMS = ("dense", "stacked", "blocks")


def load_form(cfg: SolverConfig, ctx: Context) -> str:
    """How the step forms its load F - C V - K Q (one of `LOAD_FORMS`): `load_blocks`.

    - "dense": the dense [C | K] rope blocks (`jaxhoist.assembly.load_matrix`), for short
      ropes in a batch whose designs share the parameters: the product is then one GEMM
      across the designs (a 256-design deviation sweep 1.07-1.11x faster than the element
      form).
    - "stacked": the element blocks of [C | K] side by side
      (`jaxhoist.assembly.stacked_load`), for a single run with short ropes: the load is
      three kernels a step (the step lost 14 of its 86 kernels in XLA's profile) and one
      design steps 1.04-1.08x faster than with "blocks" (7 of 8 runs side by side).
    - "blocks": ``C @ V + K @ Q`` on the element matrices (`jaxhoist.assembly.Blocks`), for
      batches that own their parameters (a parameter sweep) and for long ropes (the other
      forms are O(n^2)). In a parameter sweep the other forms would be formed per design and
      step and read back: the dense blocks with a scatter-add per design (2.0x slower for 64
      designs), the stacked ones 2 % slower.

    The dense blocks of a single run cost more than they save (1.2x slower: their assembly is
    a scatter-add). Each figure measured side by side in one process (2-core CPU);
    benchmarks/RESULTS.md compares the form taken with "blocks" for each kind of run.
    """
    if cfg.n_elements > DENSE_ROPE_MAX:
        return "blocks"
    if ctx.batch_axis is None:
        return "stacked"
    return "dense" if ctx.shared else "blocks"


def load_blocks(system: System, form: str) -> jnp.ndarray | None:
    """`Frame.ck` for the `load_form` ``form``: the dense blocks ``(..., k, 2N, 4N)``, the
    stacked element blocks ``(..., k, n, 6, 12)`` or None ("blocks"); ``...``: the leading
    batch axes of ``system`` (the steps of a plan). Units of C and K (N s/m, N/m and their
    torsional counterparts)."""
    if form not in LOAD_FORMS:
        raise ValueError(f"load form {form!r} is not one of {LOAD_FORMS}")
    if form == "dense":
        dense = load_matrix
        for _ in system.C.ropes.shape[:-4]:
            dense = jax.vmap(dense)
        return dense(system.C, system.K)
    if form == "stacked":
        return stacked_load_matrix(system.C, system.K)
    return None


def unrolled_factor(ctx: Context) -> bool:
    """Whether the plan's step factorisation is written out (`jaxhoist.kkt.factor` ``unroll``).

    Only where every design of a batch owns its factor (a parameter sweep: the elimination's
    elementwise work is as wide as the batch): there the written-out pivots run 1.08-1.11x
    faster (64 designs; the run compiles in 11.0-12.1 s instead of 9.6-10.2 s; two runs side
    by side in one process, one of them benchmarks/RESULTS.md). A single run, and designs
    sharing their factor, take the looped elimination (a scan over the pivots): as fast, and
    the smaller program.
    """
    return ctx.batch_axis is not None and not ctx.shared


def prepare(
    params, profile, dev, cfg: SolverConfig, batch_axis: str | None = None, shared: bool = False, split: bool = True
):
    """The run's `Context` and the deviation broadcast to the ropes.

    ``split``: some grid step may contain a jump of a(t) (`steps_split`; static).
    """
    layout = Layout(params.n_ropes, cfg.n_elements, 0 if params.equaliser is None else params.n_ropes)
    jumps = jnp.sort(jnp.asarray(profile.jump_times, dtype=jnp.float64).reshape(-1))
    basis = integral_basis(cfg.n_elements)
    ctx = Context(layout, cons.matrix(params, layout), basis, jumps, batch_axis, shared, split)
    return ctx, dev.for_ropes(params.n_ropes)


def any_design(pred, ctx: Context):
    """Predicate for a ``lax.cond`` whose branch is rarely needed (restarts, impacts, splits).

    Under ``vmap`` a batched predicate turns the cond into a select that evaluates the rare
    branch at every step for every design. Inside a batch with a named axis
    (``ctx.batch_axis``, as `jaxhoist.sweep` runs it) the predicate becomes "any design
    needs it" (a ``psum`` over the axis: unbatched), so the cond stays a branch; the branch
    itself then applies per design with ``where`` on ``pred``.
    """
    if ctx.batch_axis is None:
        return pred
    return jax.lax.psum(pred.astype(jnp.int32), ctx.batch_axis) > 0


def frame(params, profile, dev, cfg: SolverConfig, ctx: Context, t, dt, side: int, factored: bool = True) -> Frame:
    """The `Frame` at ``t`` [s] for a step of ``dt`` [s]; ``side``: limit of a(t).

    ``factored``: also factor the step matrix (`jaxhoist.kkt.factor`).
    """
    l, v, a = profile.kinematics(t, side)
    e, de, dde = dev.displacement(l, v, a, profile.start_length, params.R)
    stiff = cons.link_stiffness(params, l, cfg.n_elements)
    k = params.n_ropes
    co = coefficients(cfg)
    comp = jnp.concatenate([jnp.ones(2 * k), compliance(stiff, dt, co.beta_eff), jnp.ones(k)])
    b, db, ddb = cons.rhs(e), cons.rhs(de), cons.rhs(dde)
    if params.equaliser is not None:
        comp = jnp.concatenate([comp, eqm.extra_compliance(params, co.beta_eff * dt**2)])
        zero = jnp.zeros(1 + k)
        b = jnp.concatenate([b, eqm.extra_targets(params)])
        db, ddb = jnp.concatenate([db, zero]), jnp.concatenate([ddb, zero])
    system = assemble(params, l, v, a, cfg.n_elements, ctx.basis, cfg.formulation)
    fac = factor(step_matrix(system, dt, co.beta_eff, co.gamma_eff), ctx.shared) if factored else None
    ck = load_blocks(system, load_form(cfg, ctx)) if factored else None
    return Frame(l, system, b, db, ddb, e, comp, fac, ck)


def state_rows(params, ctx: Context, fr: Frame, mask, stop) -> cons.ConstraintRows:
    """The step's `jaxhoist.constraints.ConstraintRows` for a state's masks."""
    return cons.ConstraintRows(
        ctx.G, cons.state_targets(params, fr.b, stop), cons.state_weights(params, mask, stop), fr.comp
    )


def jumps_at(profile, t):
    """Whether a(t) jumps at ``t`` [s] (its one-sided limits differ)."""
    _, _, a_left = profile.kinematics(t, -1)
    _, _, a_right = profile.kinematics(t, +1)
    return a_left != a_right


def plan(params, profile, dev, cfg: SolverConfig, ctx: Context, i, factored: bool = True) -> Plan:
    """The `Plan` of grid step ``i`` -> ``i + 1`` (t = i dt)."""
    dt = cfg.dt
    t0, t1 = i * dt, (i + 1) * dt
    inside = jnp.any((ctx.jumps > t0 + JUMP_TOLERANCE) & (ctx.jumps < t1 - JUMP_TOLERANCE))
    return Plan(frame(params, profile, dev, cfg, ctx, t1, dt, -1, factored), jumps_at(profile, t1), inside)


def plans(params, profile, dev, cfg: SolverConfig, ctx: Context, i0, count: int) -> Plan:
    """The `Plan` of the ``count`` grid steps from ``i0``, stacked ``(count, ...)``.

    Kinematics and assembly are vmapped over the steps; the step matrices are then factored
    together (`jaxhoist.kkt.factor` of the stack), steps and ropes forming one long
    minor batch axis of the elimination: a few large, vectorised kernels for many steps.
    """
    pl = jax.vmap(lambda j: plan(params, profile, dev, cfg, ctx, i0 + j, factored=False))(jnp.arange(count))
    co = coefficients(cfg)
    fac = factor(step_matrix(pl.frame.system, cfg.dt, co.beta_eff, co.gamma_eff), ctx.shared, unrolled_factor(ctx))
    ck = load_blocks(pl.frame.system, load_form(cfg, ctx))
    return pl._replace(frame=pl.frame._replace(factor=fac, ck=ck))
