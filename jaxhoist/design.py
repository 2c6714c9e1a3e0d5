"""Drum tolerance design: the largest tolerable radius error, and joint tolerance allocation.

Both use gradients of the simulation. ``max_tolerable_xi`` (`jaxhoist.xi_tolerance`,
re-exported here) runs a safeguarded Newton iteration on the smooth tension-imbalance metric
with exact derivatives by forward-mode differentiation (``jax.jvp``) through the whole
descent. ``allocate_tolerances`` exploits
that with tight ropes the model is *linear* in the drive deviation: e_i(t) is linear in
(xi_i, kappa_i cos alpha_i, kappa_i sin alpha_i), so the tension history of any drum sample is
an exact superposition of 3k + 1 simulated basis responses (`jaxhoist.superposition`, whose
names this module re-exports); the sampled 95th percentile is then optimised with optax and
verified by re-simulating a fresh sample.

With a tension equaliser (``params.equaliser``, docs/equaliser.md) both work on the
equalised hoist's imbalance; ``allocate_tolerances`` then also requires each drum to stay
within the stroke (`jaxhoist.stroke_design.max_stroke_xi` sizes xi against the stroke alone).
"""

from __future__ import annotations

import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import equaliser as eqm
from . import limits, metrics
from .batch import sweep
from .compilation import LazyJit, jit_quick, quick_options
from .motion import TrapezoidalProfile
from .params import HoistParams
from .solver import SolverConfig

# The superposition tools, re-exported (``design.superpose`` etc., as before the split).
from .superposition import (
    DESIGN_CONFIG,
    basis_responses,
    bound_rank,
    check_basis,
    draw_sets,
    drum_deviations,
    reported_values,
    sample_p95,
)
from .superposition import TensionHistory as TensionHistory
from .superposition import drum_imbalance as drum_imbalance
from .superposition import superposable as superposable
from .superposition import superpose as superpose
from .superposition import uniform_draws as uniform_draws

# The search of one drum's radius error, re-exported (``design.max_tolerable_xi`` etc.).
from .xi_tolerance import XiTolerance as XiTolerance
from .xi_tolerance import max_tolerable_xi as max_tolerable_xi
from .xi_tolerance import radius_error_deviation as radius_error_deviation


class ToleranceAllocation(NamedTuple):
    """Result of `allocate_tolerances`.

    Attributes:
        t_xi, t_kappa: Tolerances [-] (xi_i ~ U(-t_xi, t_xi), kappa_i ~ U(0, t_kappa)); in a drum
            maker's units see `jaxhoist.metrics.tolerance_units`.
        cost: c_xi / t_xi + c_kappa / t_kappa.
        p95: 95th percentile of the imbalance over the design sample at the optimum [-].
        limit: The imbalance limit [-].
        fresh_p95: The same over a fresh sample 16x larger (superposed) [-].
        verify_p95: Over ``verify`` fresh drums re-simulated with the full model (hard slack;
            None if not verified) [-].
        verify_max_abs_error: Largest difference between the superposed and the re-simulated
            imbalance of those drums [-].
        history: ``(step, cost, constrained value)`` during the optimisation.
        p95_bound: The constrained value at the optimum: the order-statistics upper
            ``confidence`` bound on the P95 (None when allocating on the sample P95 itself).
        confidence: Confidence level of ``p95_bound`` (None: the sample P95 was constrained).
        bound_rank: Which order statistic (1-based, of ``samples``) is the bound.
    """

    t_xi: float
    t_kappa: float
    cost: float
    p95: float
    limit: float
    fresh_p95: float
    verify_p95: float | None
    verify_max_abs_error: float | None
    history: list
    p95_bound: float | None = None
    confidence: float | None = None
    bound_rank: int | None = None


#: Drums per compiled call of the verification sweep (`allocate_tolerances`).
VERIFY_CHUNK = 32


def verification_chunk(verify: int) -> int | None:
    """Designs per compiled call of the verification of ``verify`` drums (None when there is none):
    the ``chunk`` for `basis_responses` that makes the basis and the verification one program."""
    return min(verify, VERIFY_CHUNK) if verify else None


def allocate_tolerances(
    limit: float = 0.10,
    c_xi: float = 1.0,
    c_kappa: float = 1.0,
    samples: int = 64,
    params: HoistParams | None = None,
    profile=None,
    config: SolverConfig = DESIGN_CONFIG,
    seed: int = 0,
    steps: int = 300,
    learning_rate: float = 0.05,
    verify: int = 16,
    settle: float = metrics.SETTLE,
    progress: bool = False,
    confidence: float | None = 0.95,
    basis=None,
) -> ToleranceAllocation:
    """Tolerances (t_xi, t_kappa) minimising c_xi / t_xi + c_kappa / t_kappa subject to a
    bound on the P95 of the imbalance over ``samples`` fixed reparameterised drums.

    With ``confidence`` (default 0.95) the constrained value is a distribution-free upper
    confidence bound on the P95 (an order statistic, `bound_rank`): the P95 of the
    drums a manufacturer makes stays within ``limit`` with that confidence, which the sample
    P95 alone does not promise (a design driven to P95 = limit on 64 drums gives about 10.5 %
    on a fresh sample 16x larger). ``confidence=None`` constrains the sample P95 itself.

    Adam (optax) on log-tolerances with a quadratic penalty whose weight doubles every 50
    steps, then an exact feasibility scaling (bisection on a common factor) so the constraint
    holds at the reported optimum. ``verify`` > 0 re-simulates that many fresh drums with the
    full model (hard slack) and reports their P95 and the superposition error; the P95 of a
    fresh sample 16x the design size (superposed: exact while the ropes stay tight) is reported
    as ``fresh_p95``.

    With an equaliser (``params.equaliser``) each drum's value is the larger of its imbalance
    and limit x peak |y_i| / stroke (the smallest stroke; `sample_p95`): the allocation keeps
    the drums within the imbalance limit and within the stroke. The basis runs without stops
    (linear); the verification runs the full model, where a drum at a stop scores ``limit``.

    ``basis``: the `basis_responses` of the same case when already computed (None: computed
    here).

    The cost is flat along the constraint: a change of the gradient at round-off (1e-16)
    moves the tolerances after 300 Adam steps by up to ~1e-3 relative and the cost by less
    than 1e-6. Read the tolerances to three digits.
    """
    if not (isinstance(limit, (int, float)) and 0 < limit < 1):
        raise ValueError(f"limit = {limit!r} must be a fraction in (0, 1)")
    for name, val in (("c_xi", c_xi), ("c_kappa", c_kappa)):
        if not (isinstance(val, (int, float)) and val > 0):
            raise ValueError(f"{name} = {val!r} must be > 0 (relative cost weight)")
    samples = limits.check_count("samples", samples, limits.MAX_DESIGNS, "drum samples", minimum=20)
    verify = limits.check_count("verify", verify, limits.MAX_DESIGNS, "fresh drums re-simulated", minimum=0)
    try:  # any integer, NumPy and JAX integer scalars included
        key = None if isinstance(seed, bool) else operator.index(seed)
    except TypeError:
        key = None
    if key is None or not -(2**63) <= key <= 2**63 - 3:  # seed + 2 must fit an int64
        raise ValueError(f"seed = {seed!r} must be an integer in [-2**63, 2**63 - 3] (the drum samples' random keys)")
    if confidence is not None and not (isinstance(confidence, float) and 0.5 <= confidence < 1):
        raise ValueError(f"confidence = {confidence!r} must be None or a fraction in [0.5, 1)")
    rank = None if confidence is None else bound_rank(samples, 0.95, confidence)
    params = HoistParams.paper() if params is None else params
    profile = TrapezoidalProfile() if profile is None else profile
    k = params.n_ropes
    if basis is None:  # in the verification's program (compiled once for both)
        basis = basis_responses(params, profile, config, progress=progress, chunk=verification_chunk(verify))
    check_basis(basis, k)
    # One compiled call per evaluation on the basis (op by op: ~0.3 s each, 80 or so of them).
    p95_at = LazyJit(sample_p95, static_argnames=("settle", "smooth", "q", "rank", "stroke", "limit"))
    # The design sample (seed), the verification drums (seed + 1), the fresh sample (seed + 2).
    draws, vd, fresh = draw_sets(np.int64(key), (samples, verify, 16 * samples), k)
    # With an equaliser each drum must also stay within the (smallest) stroke.
    within = {} if params.equaliser is None else {"stroke": float(jnp.min(params.equaliser.stroke)), "limit": limit}

    def p95(log_t):  # the constrained value: the sample P95 or its upper confidence bound
        return p95_at(basis, jnp.exp(log_t[0]), jnp.exp(log_t[1]), draws, settle, rank=rank, **within)[0]

    # Start from tolerances that put each alone at half the limit (linear scaling).
    # (float64 arrays, as p95 passes them: the same compiled program, not a weakly typed twin)
    small, tiny = jnp.float64(1e-4), jnp.float64(1e-12)
    g_xi = float(p95_at(basis, small, tiny, draws, settle, rank=rank, **within)[0]) / 1e-4
    g_ka = float(p95_at(basis, tiny, small, draws, settle, rank=rank, **within)[0]) / 1e-4
    log_t = jnp.log(jnp.array([0.5 * limit / g_xi, 0.5 * limit / g_ka]))
    cost = lambda lt: c_xi / jnp.exp(lt[0]) + c_kappa / jnp.exp(lt[1])
    cost0 = float(cost(log_t))

    opt = optax.adam(learning_rate)
    state = opt.init(log_t)

    @jit_quick
    def update(log_t, state, mu):
        def loss(lt):
            viol = jax.nn.relu(p95(lt) / limit - 1.0)
            return cost(lt) / cost0 + mu * viol**2

        # Forward mode: two inputs, and the (samples, steps, k) superposition stays one fused
        # pass (reverse mode stores it and reduces it per coefficient: 1.7x slower, measured).
        g = jax.jacfwd(loss)(log_t)
        upd, state = opt.update(g, state)
        return optax.apply_updates(log_t, upd), state

    history, mu = [], 10.0
    for i in range(steps):
        if i and i % 50 == 0:
            mu *= 2.0
        log_t, state = update(log_t, state, mu)
        if i % 25 == 0 or i == steps - 1:
            history.append((i, float(cost(log_t)), float(p95(log_t))))
    # Feasibility: scale both tolerances by a common factor so that P95 = limit (bisection on
    # the log-factor; P95 is increasing in it).
    lo, hi = -5.0, 5.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(p95(log_t + mid)) <= limit:
            lo = mid
        else:
            hi = mid
    log_t = log_t + lo
    t_xi, t_kappa = (float(x) for x in jnp.exp(log_t))
    bound = float(p95(log_t))
    vals = reported_values(basis, t_xi, t_kappa, draws, fresh, vd, settle, **within)
    p, fresh_p95, imb_sup = float(vals[0]), float(vals[1]), np.asarray(vals[2])
    v_p95 = v_err = None
    if verify:
        devs = drum_deviations(t_xi, t_kappa, vd)
        hard, options = config.replace(slack="hard"), quick_options()  # basis_responses' program
        res = sweep(params, profile, devs, hard, chunk_size=VERIFY_CHUNK, progress=progress, compiler_options=options)
        # One compiled call (op by op it compiles a dozen small programs, ~0.6 s).
        simulated = TensionHistory(res.t, res.tension_bottom)
        imb_sim = np.asarray(jit_quick(metrics.tension_imbalance)(simulated, settle=settle))
        if within:  # the full model's stops cap |y| at the stroke: a drum that reaches one scores limit
            imb_sim = np.maximum(imb_sim, limit * np.asarray(eqm.peak_stroke(res)) / within["stroke"])
        v_p95 = float(np.quantile(imb_sim, 0.95))
        v_err = float(np.abs(imb_sim - imb_sup).max())
    return ToleranceAllocation(
        t_xi,
        t_kappa,
        float(cost(log_t)),
        p,
        limit,
        fresh_p95,
        v_p95,
        v_err,
        history,
        None if rank is None else bound,
        confidence,
        rank,
    )
