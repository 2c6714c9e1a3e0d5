"""Superposition of basis responses: the tension history of any drum, exactly, from 3k + 1 runs.

With tight ropes (slack "off") the model is linear in the drive deviation, and the deviation
e_i(t) = kappa_i R sin(p_i + alpha_i) + xi_i s(t) is linear in (xi_i, kappa_i cos alpha_i,
kappa_i sin alpha_i): the response to any drum sample is the no-deviation response plus a
weighted sum of the responses to 3k unit deviations (`basis_responses`, `superpose`). The
tolerance tools of `jaxhoist.design` evaluate thousands of drums this way, differentiably.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import equaliser as eqm
from . import metrics
from .batch import sweep
from .compilation import LazyJit, quick_options
from .deviation import DriveDeviation
from .motion import TrapezoidalProfile
from .params import HoistParams
from .result import DIFFERENTIABLE_FIELDS
from .solver import SolverConfig

#: Default solver settings for design: paper discretisation, ropes tight ("off"), records every 10 ms.
DESIGN_CONFIG = SolverConfig(n_elements=5, dt=1e-3, record_every=10, slack="off")


#: Size of the basis runs' deviations [-] (xi_i, kappa_i): far below any slack onset (the
#: paper's ropes slacken from xi ~ 1e-3), while T_i - T_0 keeps ~10 significant digits.
BASIS_SCALE = 1e-5

#: The `jaxhoist.Result` fields that are linear in the deviation while the ropes stay tight (the
#: ones `basis_responses` scales to unit deviations; the others are the no-deviation run's).
#: The slack mask and the constraint residual are not linear in the deviation.
LINEAR_FIELDS = tuple(f for f in DIFFERENTIABLE_FIELDS if f not in ("mask", "constraint_residual"))


def basis_deviations(k: int, scale: float = 1.0, designs: int | None = None) -> DriveDeviation:
    """The 3k + 1 basis deviations of size ``scale``: none, xi_i, kappa_i at alpha = 0, kappa_i at
    alpha = pi/2; ``designs`` > 3k + 1 pads them with copies of the first (no deviation)."""
    # NumPy, not jax.numpy: built op by op, these constants cost a dozen small compilations.
    eye, zero = scale * np.eye(k), np.zeros(k)
    rows = [(zero, zero, zero)]
    rows += [(zero, zero, eye[i]) for i in range(k)]
    rows += [(eye[i], zero, zero) for i in range(k)]
    rows += [(eye[i], np.full(k, np.pi / 2), zero) for i in range(k)]
    rows += rows[:1] * max(0, (designs or 0) - len(rows))
    kap, alp, xi = (np.stack(c) for c in zip(*rows))
    lobes = np.broadcast_to(np.arange(1, k + 1, dtype=np.float64), kap.shape)
    return DriveDeviation(kappa_s=kap, lobes=lobes, alpha=alp, xi=xi)


def basis_responses(
    params=None, profile=None, config: SolverConfig = DESIGN_CONFIG, progress=False, chunk: int | None = None
):
    """The 3k + 1 responses to unit basis deviations (`basis_deviations`), stacked ``(3k + 1, ...)``.

    The runs take deviations of `BASIS_SCALE` under the full model (slack "hard", an
    equaliser's stops out of reach) and are scaled to unit size: R_0 + (R_i - R_0) / BASIS_SCALE
    for the `LINEAR_FIELDS` (exact while every rope stays tight: the model is linear in the
    deviation then). It is the program that `allocate_tolerances` verifies with, so one
    compilation serves both. ``chunk``: run the basis in chunks of that many designs (the
    verification's, `verification_chunk`; padded with no-deviation runs), so that the
    programs are the same one. Should a basis run go slack (a hoist without margin for
    1e-5 of radius error), the basis is rerun without slack (slack "off"), at unit size.

    Returns:
        A `jaxhoist.Result` with a leading axis of 3k + 1 on every field.
    """
    params = HoistParams.paper() if params is None else params
    profile = TrapezoidalProfile() if profile is None else profile
    k, free = params.n_ropes, eqm.unlimited(params)
    n = 3 * k + 1
    devs = basis_deviations(k, BASIS_SCALE, designs=chunk)
    # A full descent of 16 designs runs about as long as it compiles (~4 s and ~5 s): compiled
    # with the quick options (jaxhoist.compilation) it ran at the same speed (1.00x, side by
    # side in one process, 3 rounds) and compiled in 3.2 s instead of 5.1 s.
    hard, options = config.replace(slack="hard"), quick_options()
    res = sweep(free, profile, devs, hard, chunk_size=chunk or n, progress=progress, compiler_options=options)
    # On the host (NumPy: the same IEEE operations), not op by op in XLA: each field's slice
    # and scaling would be a small compilation (~0.05 s each, measured).
    res = jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], res)
    if bool(np.any(res.slack)) or not bool(np.all(res.valid)):
        off = config.replace(slack="off")
        return sweep(free, profile, basis_deviations(k), off, progress=progress, compiler_options=options)

    def unit(x):  # times the reciprocal: what XLA made of the division, so the basis is unchanged
        return x[:1] + (x - x[:1]) * (1.0 / BASIS_SCALE)

    scaled = {f: unit(getattr(res, f)) for f in LINEAR_FIELDS if getattr(res, f) is not None}
    return jax.tree_util.tree_map(jnp.asarray, res._replace(**scaled))


def superpose(basis, xi, kappa, alpha, field: str = "tension_bottom"):
    """Bottom tensions ``(S, steps, k)`` [N] of drum samples from the basis responses (exact, tight).

    ``xi``, ``kappa``, ``alpha``: ``(S, k)``. e_i = kappa_i R sin(p + alpha_i) + xi_i s is linear in
    (xi_i, kappa_i cos alpha_i, kappa_i sin alpha_i). ``field``: any linear output of the
    basis ``(3k + 1, steps, k)``, e.g. "equaliser_stroke" [m] (the stops out of reach).
    """
    T = getattr(basis, field)  # (3k+1, steps, k)
    k = xi.shape[-1]
    T0 = T[0]
    dxi, dc, ds = T[1 : k + 1] - T0, T[k + 1 : 2 * k + 1] - T0, T[2 * k + 1 :] - T0
    coef = (xi, kappa * jnp.cos(alpha), kappa * jnp.sin(alpha))
    # A sum of 3k broadcast products, not einsums: a contraction over k = 2 or 3 is a poor
    # matrix product (0.5 GFLOP/s here); as products it fuses with the metric that follows into
    # one pass over (S, steps, k) (the tolerance optimisation: 2.4x per Adam step, measured).
    out = T0
    for c, d in zip(coef, (dxi, dc, ds)):
        for i in range(k):
            out = out + c[..., i, None, None] * d[i]
    return out


class TensionHistory(NamedTuple):
    """The two fields of a `jaxhoist.Result` that `jaxhoist.metrics.tension_imbalance`
    reads: times ``(..., steps)`` [s] and bottom tensions ``(..., steps, k)`` [N]."""

    t: jnp.ndarray
    tension_bottom: jnp.ndarray


@functools.partial(jax.jit, static_argnums=(1, 2))  # one compiled call (op by op: ~0.4 s of compiles)
def uniform_draws(key, samples: int, k: int):
    """Reparameterised drum draws ``(u, v, alpha)``, each ``(samples, k)``: u ~ U(-1, 1) scales the
    radius tolerance, v ~ U(0, 1) the roundness tolerance, alpha ~ U(0, 2 pi) the phase."""
    ku, kv, ka = jax.random.split(key, 3)
    return (
        jax.random.uniform(ku, (samples, k), minval=-1.0, maxval=1.0),
        jax.random.uniform(kv, (samples, k)),
        jax.random.uniform(ka, (samples, k), maxval=2 * jnp.pi),
    )


@functools.partial(jax.jit, static_argnums=(1, 2))  # the seed traced: one program for every seed
def draw_sets(seed, sizes: tuple, k: int) -> tuple:
    """Several sets of `uniform_draws` in one compiled call (each alone compiles for ~0.4 s).

    Args:
        seed: The first set's random seed, an integer (set i uses ``seed + i``).
        sizes: Drums per set (a tuple of ints; 0 gives an empty set).
        k: Ropes.

    Returns:
        One ``(u, v, alpha)`` triple per set, each ``(sizes[i], k)``: bit for bit
        ``uniform_draws(jax.random.PRNGKey(seed + i), sizes[i], k)``.
    """
    return tuple(uniform_draws(jax.random.PRNGKey(seed + i), n, k) for i, n in enumerate(sizes))


def drum_deviations(t_xi, t_kappa, draws) -> DriveDeviation:
    """The `DriveDeviation` ``(S, k)`` of drum draws (`uniform_draws`) at tolerances ``t_xi``,
    ``t_kappa`` [-]: xi = t_xi u, kappa_s = t_kappa v, phase alpha, lobes 1..k (the full
    model's inputs for what `superpose` superposes)."""
    u, v, alpha = draws
    k = u.shape[-1]
    lobes = jnp.broadcast_to(jnp.arange(1, k + 1, dtype=jnp.float64), v.shape)
    return DriveDeviation(kappa_s=t_kappa * v, lobes=lobes, alpha=alpha, xi=t_xi * u)


def superposable(params: HoistParams, config: SolverConfig) -> bool:
    """Whether the runs of ``params`` under ``config`` are exactly linear in the deviation, so
    that `superpose` gives them: tight ropes (slack "off") and no equaliser (its stops switch)."""
    return config.slack == "off" and params.equaliser is None


def check_basis(basis, k: int) -> None:
    """Refuse anything but the 3k + 1 `basis_responses` of a ``k``-rope hoist (ValueError)."""
    if getattr(basis, "tension_bottom", None) is None or basis.tension_bottom.shape[0] != 3 * k + 1:
        raise ValueError(f"basis must be the {3 * k + 1} basis_responses of this {k}-rope hoist")


def drum_imbalance(basis, xi, kappa, alpha, settle=metrics.SETTLE, smooth=True):
    """Peak tension imbalance ``(S,)`` [-] of drums ``(S, k)`` superposed from the basis
    (`jaxhoist.metrics.tension_imbalance` of `superpose`; ``smooth``: its differentiable form)."""
    T = superpose(basis, xi, kappa, alpha)
    t = jnp.broadcast_to(basis.t[0], T.shape[:2])
    return metrics.tension_imbalance(TensionHistory(t, T), smooth=smooth, settle=settle)


def drum_values(basis, xi, kappa, alpha, settle=metrics.SETTLE, smooth=True, stroke=None, limit=None):
    """The value each drum ``(S, k)`` is judged by, ``(S,)`` [-]: its peak imbalance
    (`drum_imbalance`), or with ``stroke`` [m] and ``limit`` [-] the larger of that and
    limit x peak_t,i |y_i| / stroke (within ``limit`` when the drum also stays within the stroke)."""
    imb = drum_imbalance(basis, xi, kappa, alpha, settle, smooth)
    if stroke is not None:
        y = superpose(basis, xi, kappa, alpha, "equaliser_stroke")
        imb = jnp.maximum(imb, limit * jnp.max(jnp.abs(y), axis=(-2, -1)) / stroke)
    return imb


def sample_p95(
    basis, t_xi, t_kappa, draws, settle=metrics.SETTLE, smooth=True, q=0.95, rank=None, stroke=None, limit=None
):
    """95th percentile of the imbalance over reparameterised drum draws (differentiable).

    With ``stroke`` [m] and ``limit`` [-] each drum's value is that of `drum_values`.

    Args:
        basis: `basis_responses`. t_xi, t_kappa: Tolerances [-]. draws: `uniform_draws`
            (S drums).
        settle: Settling time [s]. smooth: Smooth maximum over time (differentiable).
        q: The quantile (a Python float; linear interpolation between order statistics, as
            `jax.numpy.quantile`).
        rank: When given, return the ``rank``-th smallest value instead of the sample
            quantile (an order-statistics bound, `bound_rank`).
        stroke, limit: See above (both or neither).

    Returns:
        ``(quantile or bound, values (S,))``; NaN when any value is NaN.
    """
    u, v, alpha = draws

    def values(idx):
        return drum_values(basis, t_xi * u[idx], t_kappa * v[idx], alpha[idx], settle, smooth, stroke, limit)

    imb = values(slice(None))
    n = imb.shape[0]
    if rank is not None:
        picks, weights = [rank - 1], [1.0]
    else:  # the interpolation weights of jax.numpy.quantile's "linear" method
        pos = q * (n - 1)
        high = pos - math.floor(pos)
        picks, weights = [math.floor(pos), min(math.ceil(pos), n - 1)], [1.0 - high, high]
    # The order statistic's derivative is that of the one or two drums it picks: found on the
    # values, then recomputed alone, so a derivative costs those drums instead of all S (the
    # tangents of the other drums are dead code; forward mode per Adam step of
    # `jaxhoist.design.allocate_tolerances`: 8x cheaper, measured).
    order = jnp.argsort(jax.lax.stop_gradient(imb))
    picked = values(order[jnp.asarray(picks)])
    value = functools.reduce(jnp.add, [w * picked[j] for j, w in enumerate(weights)])
    return jnp.where(jnp.any(jnp.isnan(imb)), jnp.nan, value), imb


def reported_values(basis, t_xi, t_kappa, draws, fresh, verify, settle=metrics.SETTLE, stroke=None, limit=None):
    """What `jaxhoist.design.allocate_tolerances` reports at its tolerances, in one compiled call
    (three `sample_p95` programs compiled ~1 s apart; `jaxhoist.compilation.quick_options`):
    the P95 of ``draws`` (smooth maxima), the P95 of the ``fresh`` draws and the values
    ``(V,)`` of the ``verify`` draws (hard maxima; ``(0,)`` for none). Arguments as
    `sample_p95`'s."""
    return _reported(basis, t_xi, t_kappa, draws, fresh, verify, settle, stroke=stroke, limit=limit)


def _reported_impl(basis, t_xi, t_kappa, draws, fresh, verify, settle, stroke, limit):
    within = {"stroke": stroke, "limit": limit}
    p95 = sample_p95(basis, t_xi, t_kappa, draws, settle, **within)[0]
    fresh_p95 = sample_p95(basis, t_xi, t_kappa, fresh, settle, smooth=False, **within)[0]
    if verify[0].shape[0] == 0:
        return p95, fresh_p95, jnp.zeros((0,))
    return p95, fresh_p95, sample_p95(basis, t_xi, t_kappa, verify, settle, smooth=False, **within)[1]


_reported = LazyJit(_reported_impl, static_argnames=("settle", "stroke", "limit"))


def bound_rank(n: int, q: float = 0.95, confidence: float = 0.95) -> int:
    """The order statistic that bounds a quantile from above with a given confidence.

    The r-th smallest of n independent draws exceeds the q-quantile with probability
    P(Binomial(n, q) <= r - 1); the smallest r for which that reaches ``confidence`` is
    returned (distribution-free). For q = confidence = 0.95 it needs n >= 59; at n = 64 it is
    the sample maximum (r = 64).

    Raises:
        ValueError: When n draws cannot give that confidence.
    """
    cdf = 0.0
    for j in range(n):
        cdf += math.comb(n, j) * q**j * (1.0 - q) ** (n - j)
        if cdf >= confidence:
            return j + 1
    need = math.ceil(math.log(1.0 - confidence) / math.log(q))
    raise ValueError(
        f"samples = {n} cannot bound the {100 * q:g} % quantile with {100 * confidence:g} % confidence; "
        f"use samples >= {need} (or confidence=None to constrain the sample quantile itself)"
    )
