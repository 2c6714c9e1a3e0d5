"""Where the time of one simulation step goes (``jaxhoist simulate --timing``)."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp

from .assembly import assemble
from .assembly import combine as combine_blocks
from .deviation import DriveDeviation
from .driver import check_inputs, n_records, run, start
from .kkt import solve_kkt
from .newmark import alpha_predict
from .params import HoistParams
from .solver import SolverConfig, coefficients, is_int
from .stepping import frame, prepare, sample, state_rows, step


def time_step(
    params: HoistParams, profile, deviation: DriveDeviation, config: SolverConfig | None = None, *, repeats: int = 200
) -> dict:
    """Where the time of one step goes, measured on the run's actual inputs.

    ``us_per_call`` (and ``fraction_of_step``, relative to one full step) of
    ``assemble`` (:func:`jaxhoist.assembly.assemble` at t = dt), ``solve_kkt`` (the structured
    KKT solve of a step, :func:`jaxhoist.kkt.solve_kkt`), ``step`` (one full grid step, :func:`jaxhoist.stepping.step`:
    frame, predictor, solve, mask, impact and restart checks) and ``record`` (:func:`jaxhoist.stepping.sample`). Each
    is jit-compiled and called ``repeats`` times in a chain inside one ``lax.scan`` (every call
    depends on the previous one, so nothing is hoisted out of the loop and Python dispatch is
    excluded), after a warm-up call, timed with ``block_until_ready``; ``rest`` = step -
    assemble - solve_kkt. Then the whole run (``simulate`` without progress):
    ``compile_s``, ``run_s``, ``steps_per_s`` and ``run_us_per_step`` (recording included).
    """
    return time_step_and_run(params, profile, deviation, config or SolverConfig(), repeats)[0]


def time_step_and_run(params, profile, deviation, cfg: SolverConfig, repeats: int = 200):
    """:func:`time_step` and the run's ``Result`` (the CLI writes it)."""
    check_inputs(params, profile, deviation, cfg)
    if not (is_int(repeats) and repeats >= 1):
        raise ValueError(f"repeats = {repeats!r} must be an integer >= 1")
    n_rec = n_records(profile, cfg)
    state, _ = start(params, profile, deviation, cfg)
    co = coefficients(cfg)
    eps = 1e-300  # eps * (previous output): a data dependency without numerical effect

    def chained(setup, body, x0):
        """jit: ``setup`` once, then ``repeats`` chained calls of ``body(setup_output, x)``."""

        def run(params, profile, dev, state, x0):
            ctx, dev = prepare(params, profile, dev, cfg)
            fixed = setup(params, profile, dev, ctx, state)
            return jax.lax.scan(lambda x, _: (body(fixed, x), None), x0, None, length=repeats)[0]

        args = (params, profile, deviation, state, x0)
        fn = jax.jit(run)
        jax.block_until_ready(fn(*args))  # compile and warm up
        return 1e6 * _best_time(lambda: fn(*args), 5) / repeats

    def assemble_setup(params, profile, dev, ctx, state):
        return params, profile.kinematics(cfg.dt, -1), ctx.basis

    def assemble_body(fixed, x):
        params, (l, v, a), basis = fixed
        return _total(assemble(params, l + eps * x, v, a, cfg.n_elements, basis, cfg.formulation))

    def kkt_setup(params, profile, dev, ctx, state):
        fr = frame(params, profile, dev, cfg, ctx, cfg.dt, cfg.dt, -1)
        M, C, K, F = fr.system
        Qp, Vp = alpha_predict(state.Q, state.V, state.A, state.A_alg, cfg.dt, co)
        Keff = combine_blocks((1.0, M), (co.gamma_eff * cfg.dt, C), (co.beta_eff * cfg.dt**2, K))
        rows = state_rows(params, ctx, fr, state.mask, state.stop)
        rhs_con = (rows.b - ctx.G @ Qp) / (co.beta_eff * cfg.dt**2)
        return Keff, F - C @ Vp - K @ Qp, rows._replace(b=rhs_con)

    def kkt_body(fixed, x):
        # Matrix and load are perturbed by eps * x: no factorisation is loop-invariant.
        Keff, rhs, rows = fixed
        d = eps * x
        sol, lam = solve_kkt(Keff._replace(ropes=Keff.ropes + d, conv=Keff.conv + d), rhs + d, rows)
        return _total((sol, lam))

    def step_setup(params, profile, dev, ctx, state):
        return params, profile, dev, ctx

    def record_setup(params, profile, dev, ctx, state):
        return params, profile, dev, ctx, state

    def step_body(fixed, x):
        s, i = x
        return step(*fixed[:3], cfg, fixed[3], s, i), i + 1

    def record_body(fixed, x):
        params, profile, dev, ctx, state = fixed
        return _total(sample(params, profile, dev, cfg, ctx, state._replace(Q=state.Q + eps * x), cfg.dt))

    zero = jnp.zeros(())
    us = {
        "assemble": chained(assemble_setup, assemble_body, zero),
        "solve_kkt": chained(kkt_setup, kkt_body, zero),
        "step": chained(step_setup, step_body, (state, jnp.asarray(0, dtype=jnp.int64))),
        "record": chained(record_setup, record_body, zero),
    }
    us["rest"] = us["step"] - us["assemble"] - us["solve_kkt"]
    n_steps = n_rec * cfg.record_every
    t0 = time.perf_counter()
    compiled = run.lower(params, profile, deviation, cfg, n_rec).compile()
    compile_s = time.perf_counter() - t0
    runs: list = []

    def timed_run():
        runs.append(compiled(params, profile, deviation))
        return runs[-1]

    run_s = _best_time(timed_run, 3, budget=2.0)
    res = runs[-1]
    out = {
        "us_per_call": us,
        "fraction_of_step": {k: v / us["step"] for k, v in us.items()},
        "repeats": repeats,
        "n_steps": n_steps,
        "compile_s": compile_s,
        "run_s": run_s,
        "steps_per_s": n_steps / run_s,
        "run_us_per_step": 1e6 * run_s / n_steps,
    }
    return out, res


def _total(tree):
    """Sum of every float entry of ``tree``: uses all outputs, so none is dead code."""
    leaves = [
        jnp.sum(x) for x in map(jnp.asarray, jax.tree_util.tree_leaves(tree)) if jnp.issubdtype(x.dtype, jnp.floating)
    ]
    return sum(leaves)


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
