"""Where the time of a simulation step goes (``jaxhoist simulate --timing``, ``python -m benchmarks --timing``).

The time loop (`jaxhoist.driver`) plans groups of steps ahead: the assembly and the
factorisation of a group's step matrices run vectorised over its steps (and, in a sweep whose
designs share parameters, once for the whole batch); each step then solves with its factor and
updates the state. The split measured here follows that structure, per (batched) step:

- ``assemble``: kinematics, deviation and assembly of a plan group, per step;
- ``factor``: the factorisations (`jaxhoist.kkt.factor`, and the load blocks of `jaxhoist.frames.load_blocks`) of
  a plan group, per step;
- ``solve_kkt``: one structured KKT solve with a given factor (all designs of the batch);
- ``step``: one step of the driver's loop (plans amortised, recording of every
  ``record_every``-th step included);
- ``record``: one recorded sample;
- ``rest`` = step - assemble - factor - solve_kkt: predictor, load, mask, checks, rare
  branches, loop overhead.

Each piece is jit-compiled and called ``repeats`` times in a chain inside one ``lax.scan``
(every call depends on the previous one through an ``eps * x`` perturbation without numerical
effect, so nothing is hoisted out of the loop and Python dispatch is excluded), after a
warm-up call, timed with ``block_until_ready`` (best of 5).

Flops (`time_step` and `time_batched_step` alike): ``kflop`` is XLA's cost analysis of each
piece as written, before XLA's optimisation, per (batched) step (``step``: the planned share
plus one common-path step, both branches of the rare restart/impact branch counted as the cost
analysis counts them), and ``gflop_per_s`` the step's flops over its measured time.
``kflop_compiled`` is the same count of the compiled programs: after fusion, a fusion that reads
part of an elementwise producer it duplicated counts the producer over its whole shape (in a
64-design parameter sweep the factorisation counted 51.8 kflop a design-step compiled, 5.7 as
written). Where a backend cannot count the program as written (JAX's PJRT plugins, e.g. CUDA),
``kflop`` is the compiled count and ``kflop_source`` says so.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from . import constraints as cons
from .batching import AXIS, layout, parameters_shared
from .deviation import DriveDeviation
from .driver import advance_impl, check_inputs, n_records, plan_group, run, split_needed, start_impl
from .frames import plan, plans, prepare, state_rows, unrolled_factor
from .kkt import factor, solve_factored
from .newmark import alpha_predict, dynamic_load, step_matrix
from .params import HoistParams
from .solver import SolverConfig, coefficients, is_int
from .stepping import sample

EPS = 1e-300  # eps * (previous output): a data dependency without numerical effect


def time_step(
    params: HoistParams, profile, deviation: DriveDeviation, config: SolverConfig | None = None, *, repeats: int = 200
) -> dict:
    """Where the time of one step goes, measured on the run's actual inputs (one design).

    Returns ``us_per_call`` (and ``fraction_of_step``, relative to one full step) of
    ``assemble``, ``factor``, ``solve_kkt``, ``step``, ``record`` and ``rest`` (see the module
    docstring), then the whole run, compiled as one program (`jaxhoist.driver.run`: the
    arithmetic of ``simulate``, which compiles it as two, `jaxhoist.driver.start_config`):
    ``compile_s``, ``run_s``, ``steps_per_s`` and ``run_us_per_step`` (recording included).
    """
    return time_step_and_run(params, profile, deviation, config or SolverConfig(), repeats)[0]


def time_step_and_run(params, profile, deviation, cfg: SolverConfig, repeats: int = 200):
    """`time_step` and the run's ``Result`` (the CLI writes it)."""
    check_inputs(params, profile, deviation, cfg)
    if not (is_int(repeats) and repeats >= 1):
        raise ValueError(f"repeats = {repeats!r} must be an integer >= 1")
    n_rec = n_records(profile, cfg)
    out = split_step(params, profile, deviation, cfg, None, repeats)
    t0 = time.perf_counter()
    compiled = run.lower(params, profile, deviation, cfg, n_rec, split=split_needed(profile, cfg)).compile()
    compile_s = time.perf_counter() - t0
    runs: list = []

    def timed_run():
        runs.append(compiled(params, profile, deviation))
        return runs[-1]

    run_s = _best_time(timed_run, 3, budget=2.0)
    n_steps = n_rec * cfg.record_every
    out.update(
        n_steps=n_steps,
        compile_s=compile_s,
        run_s=run_s,
        steps_per_s=n_steps / run_s,
        run_us_per_step=1e6 * run_s / n_steps,
    )
    return out, runs[-1]


def time_batched_step(
    params: HoistParams, profile, deviations: DriveDeviation, config: SolverConfig | None = None, *, repeats: int = 20
) -> dict:
    """`time_step` for one batched step of a sweep (`jaxhoist.sweep` inputs, one chunk).

    Any leaf of ``params`` / ``deviations`` may carry the batch axis, laid out as the sweep
    lays it out (`jaxhoist.batching.layout`: batched leaves whose designs agree unbatched), so
    designs sharing parameters share assembly and factorisation, as in the sweep. Adds
    ``batch`` (B), ``shared``, ``us_per_design_step`` (``us_per_call`` / B), and the flop
    counts of the module docstring.
    """
    cfg = config or SolverConfig()
    params, deviations, p_axes, d_axes, B = layout(params, deviations)
    out = split_step(params, profile, deviations, cfg, (p_axes, d_axes, B), repeats)
    out["us_per_design_step"] = {k: v / B for k, v in out["us_per_call"].items()}
    return out


def split_step(params, profile, dev, cfg: SolverConfig, batch=None, repeats: int = 20) -> dict:
    """The per-step split of `time_step` (``batch`` None) or `time_batched_step`
    (``batch`` = ``(p_axes, d_axes, B)``)."""
    if batch is None:
        axis, shared, B = None, False, 1

        def vm(f, extra=()):
            return f
    else:
        p_axes, d_axes, B = batch
        shared = parameters_shared(p_axes)

        def vm(f, extra=()):  # f(params, dev, *extra, [x]) vmapped as jaxhoist.sweep does; x unbatched
            def g(p, d, *xs):
                axes = (p_axes, d_axes) + tuple(extra) + (None,) * (len(xs) - len(extra))
                return jax.vmap(f, in_axes=axes, axis_name=AXIS)(p, d, *xs)

            return g

        axis = AXIS
    every, group = cfg.record_every, plan_group(cfg.record_every)
    co = coefficients(cfg)
    i0 = jnp.asarray(3, jnp.int64)

    def scaled(tree, x):  # every float leaf times (1 + eps x): depends on x, unchanged in value
        return jax.tree_util.tree_map(
            lambda a: a * (1.0 + EPS * x) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
        )

    def context(p, d):
        return prepare(p, profile, d, cfg, axis, shared)

    def initial(p, d):
        return start_impl(p, profile, d, cfg)[0]

    state = jax.jit(vm(initial))(params, dev)
    state_axes = (jax.tree_util.tree_map(lambda _: 0, state),)

    def assemble_body(p, d, x):
        p = scaled(p, x)
        ctx, d = context(p, d)
        return _total(jax.vmap(lambda j: plan(p, profile, d, cfg, ctx, i0 + j, factored=False))(jnp.arange(group)))

    def group_plans(p, d):
        ctx, d = context(p, d)
        return plans(p, profile, d, cfg, ctx, i0, group)

    def factor_body(p, d, x):
        ctx, _ = context(p, d)
        sys_ = scaled(group_plans(p, d).frame.system, x)
        fac = factor(step_matrix(sys_, cfg.dt, co.beta_eff, co.gamma_eff), ctx.shared, unrolled_factor(ctx))
        return _total(fac) + _total(group_plans(p, d).frame.ck)

    def solve_setup(p, d, s):
        fr = jax.tree_util.tree_map(lambda a: a[0], group_plans(p, d).frame)
        Qp, Vp = alpha_predict(s.Q, s.V, s.A, s.A_alg, cfg.dt, co)
        ctx, _ = context(p, d)
        rows = state_rows(p, ctx, fr, s.mask, s.stop)  # the equaliser's rows too, when fitted
        rows = rows._replace(b=(rows.b - ctx.G @ Qp) / (co.beta_eff * cfg.dt**2))
        return dynamic_load(fr.system, Vp, Qp, fr.ck), rows, fr.factor

    load, rows, fac = jax.jit(vm(solve_setup, state_axes))(params, dev, state)
    if shared:  # one factor for the whole batch, as in the loop (not B copies)
        fac = jax.tree_util.tree_map(lambda a: a[0], fac)
    # An in_axes pytree of the rows: G and the compliances shared when the parameters are.
    rows_axes = cons.ConstraintRows(None if shared else 0, 0, 0, None if shared else 0)  # type: ignore[arg-type]
    fac_axes = jax.tree_util.tree_map(lambda _: None if shared else 0, fac)

    def solve_body(p, d, load, rows, fac, x):
        return _total(solve_factored(fac, load * (1.0 + EPS * x), rows))

    def step_body(p, d, s, x):
        s = jax.tree_util.tree_map(lambda a: a + EPS * x if jnp.issubdtype(a.dtype, jnp.floating) else a, s)
        # The record index depends on x too (its value stays 0): with a constant one, the
        # plan (assembly, factorisation: functions of time alone) would be hoisted out of the
        # timing loop and the step would look cheaper than it is.
        first = (EPS * x > 1.0).astype(jnp.int64)
        return _total(advance_impl(p, profile, d, cfg, s, 1, first, axis, shared))

    def record_body(p, d, s, x):
        ctx, d = context(p, d)
        return _total(sample(p, profile, d, cfg, ctx, s._replace(Q=s.Q + EPS * x), cfg.dt))

    if shared:  # G and the compliances are shared too; loads, targets and weights are per design
        rows = rows._replace(G=rows.G[0], compliance=rows.compliance[0])
    pieces = {
        "assemble": (assemble_body, (), (), group),
        "factor": (factor_body, (), (), group),
        "solve_kkt": (solve_body, (load, rows, fac), (0, rows_axes, fac_axes), 1),
        "step": (step_body, (state,), state_axes, every),
        "record": (record_body, (state,), state_axes, 1),
    }
    us, written, compiled = {}, {}, {}
    for name, (body, extra, axes, per) in pieces.items():
        t, written[name], compiled[name] = _chained(vm(body, axes), (params, dev) + tuple(extra), repeats)
        us[name] = t / per
    us["rest"] = us["step"] - us["assemble"] - us["factor"] - us["solve_kkt"]
    counted = all(v is not None for v in written.values())
    kflop = _per_step(written if counted else compiled, group, every)
    return {
        "us_per_call": us,
        "fraction_of_step": {k: v / us["step"] for k, v in us.items()},
        "kflop": kflop,
        "kflop_source": "as written" if counted else "compiled",
        "kflop_compiled": _per_step(compiled, group, every),
        "gflop_per_s": kflop["step"] / us["step"],
        "repeats": repeats,
        "batch": B,
        "shared": shared,
        "plan_group": group,
    }


def _per_step(flops: dict, group: int, every: int) -> dict:
    """kflop per step of each piece from the flops of one call of each (`_chained`)."""
    # XLA counts a loop body once: one record's advance is the plan of a group, one step and a
    # sample. Per step: the plan's share, that one step, and the share of the sample.
    planned = flops["assemble"] + flops["factor"]
    one_step = max(flops["step"] - planned - flops["record"], 0.0)
    kflop = {
        "assemble": flops["assemble"] / group / 1e3,
        "factor": flops["factor"] / group / 1e3,
        "solve_kkt": flops["solve_kkt"] / 1e3,
        "record": flops["record"] / 1e3,
        "step": (planned / group + one_step + flops["record"] / every) / 1e3,
    }
    kflop["rest"] = max(kflop["step"] - kflop["assemble"] - kflop["factor"] - kflop["solve_kkt"], 0.0)
    return kflop


def _flops(cost) -> float | None:
    """The ``flops`` of an XLA cost analysis (a dict, a list of one), or None where the backend
    gave none."""
    cost = cost[0] if isinstance(cost, list) else cost
    return float(cost.get("flops", 0.0)) if cost else None


def _chained(body, args, repeats):
    """Best time [us] of one call of ``body(*args, x) -> scalar`` in a chain of ``repeats``, and
    the flops of one call: XLA's cost analysis of the program as written (before XLA's
    optimisation) and of the compiled program (after fusion: there a fusion that reads part of
    an elementwise producer it duplicated counts the producer over its whole shape)."""

    def chain(args):
        return jax.lax.scan(
            lambda x, _: (x + EPS * jnp.sum(body(*args, x)), None), jnp.zeros(()), None, length=repeats
        )[0]

    fn = jax.jit(chain)
    jax.block_until_ready(fn(args))  # compile and warm up
    t = 1e6 * _best_time(lambda: fn(args), 5) / repeats
    lowered = jax.jit(lambda args: body(*args, jnp.zeros(()))).lower(args)
    compiled = _flops(lowered.compile().cost_analysis())
    return t, _flops(lowered.cost_analysis()), 0.0 if compiled is None else compiled


def _total(tree):
    """Sum of every float entry of ``tree``: uses all outputs, so none is dead code."""
    leaves = [
        jnp.sum(x) for x in map(jnp.asarray, jax.tree_util.tree_leaves(tree)) if jnp.issubdtype(x.dtype, jnp.floating)
    ]
    return sum(leaves) if leaves else jnp.zeros(())


def _best_time(fn, tries, budget=float("inf")):
    """Shortest wall time [s] of ``fn()`` (blocked until ready) over ``tries`` calls, fewer past ``budget`` s."""
    best, spent = float("inf"), 0.0
    for _ in range(tries):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        dt = time.perf_counter() - t0
        best, spent = min(best, dt), spent + dt
        if spent > budget:
            break
    return best
