"""Scalar design metrics of a simulated descent (tension imbalance, slack, peaks).

Every metric accepts a single ``Result`` (fields ``(steps, k)``) or a batched one (leading
batch axes ``(..., steps, k)``) and returns arrays of the batch shape (per-rope metrics: ``(..., k)``);
they are jit-able. Samples before ``settle`` [s] are excluded (the start-up transient from the
static state). The conveyance's motion (`jaxhoist.metrics_motion`) and the host-side (numpy)
metrics, the resonance margin and the JSON `summary` (`jaxhoist.metrics_summary`) live in their own
modules and are re-exported here.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .tridiagonal import unrolled_sum

if TYPE_CHECKING:  # annotations only
    from .params import HoistParams
    from .result import Result

#: Default settling time excluded from the metrics [s].
SETTLE = 5.0
#: Default sharpness of the smooth maximum (log-sum-exp) [1 / unit of the metric].
SHARPNESS = 1e4


def _late(res, settle):
    late = res.t >= settle  # (..., steps)
    if not isinstance(res.t, jax.core.Tracer) and not bool(jnp.all(jnp.any(late, axis=-1))):
        raise ValueError(f"settle = {settle:g} s leaves no samples: the run ends at t = {float(jnp.max(res.t)):g} s")
    return late


def settled(res, settle: float = SETTLE):
    """Boolean ``(..., steps)``: the samples at or after ``settle`` [s]; ValueError if a run has none."""
    return _late(res, settle)


def _smooth_max(x, where, sharpness, axis):
    """log-sum-exp maximum over ``axis``; exceeds the true max by at most log(count)/sharpness."""
    m = jax.lax.stop_gradient(jnp.max(jnp.where(where, x, -jnp.inf), axis=axis, keepdims=True))
    z = jnp.where(where, jnp.exp(sharpness * (x - m)), 0.0)
    return jnp.squeeze(m, axis) + jnp.log(jnp.sum(z, axis=axis)) / sharpness


def rope_mean(T):
    """Mean over the rope axis ``(..., k)`` -> ``(..., 1)``, as a sum of the k slices.

    Not ``jnp.mean``: XLA's CPU backend turns a reduction over a minor axis of 2 or 3 into a
    library call that is ~10x slower than the elementwise sum (it dominated the tolerance
    optimisation, whose arrays are ``(samples, steps, k)``).
    """
    return unrolled_sum(T, -1)[..., None] / T.shape[-1]


def imbalance_series(res):
    """max_i |T_i - mean_j T_j| / mean_j T_j of the bottom tensions, shape ``(..., steps)``."""
    T = res.tension_bottom
    mean = rope_mean(T)
    dev = jnp.abs(T - mean)
    peak = functools.reduce(jnp.maximum, (dev[..., i] for i in range(T.shape[-1])))  # as rope_mean
    return peak / jnp.squeeze(mean, -1)


def tension_imbalance(res, smooth: bool = False, settle: float = SETTLE, sharpness: float = SHARPNESS):
    """Peak tension imbalance at the conveyance after ``settle`` [-] (0.10 = 10 %).

        max_t max_i |T_i(t) - mean_j T_j(t)| / mean_j T_j(t)

    ``smooth=True``: a differentiable variant, log-sum-exp over time and ropes of
    sqrt((T_i - mean)^2 + eps^2)/mean with sharpness ``sharpness``; it is >= the hard value
    and exceeds it by at most log(steps * k) / sharpness (5e-4 at the defaults, 2 ropes,
    11201 samples; in practice ~1e-4 since few samples sit near the peak).
    """
    late = _late(res, settle)
    if not smooth:
        return jnp.max(jnp.where(late, imbalance_series(res), -jnp.inf), axis=-1)
    T = res.tension_bottom
    mean = rope_mean(T)
    dev = jnp.sqrt((T - mean) ** 2 + (1e-9 * mean) ** 2) / mean  # smooth |.| at 0
    k = T.shape[-1]
    flat = dev.reshape((*dev.shape[:-2], -1))
    where = jnp.repeat(late, k, axis=-1)
    return _smooth_max(flat, where, sharpness, axis=-1)


def min_tension_ratio(res, settle: float = SETTLE):
    """Smallest bottom tension over the static share m_c g / k, min over ropes and t > settle [-]."""
    late = _late(res, settle)[..., None]
    T = res.tension_bottom
    T0 = jnp.mean(T[..., :1, :], axis=-1)  # t = 0: the static share
    return jnp.min(jnp.where(late, T, jnp.inf), axis=(-2, -1)) / jnp.squeeze(T0, -1)


def slack_fraction(res, settle: float = 0.0):
    """Fraction of recorded samples after ``settle`` with any rope slack [-]."""
    late = _late(res, settle)
    anyslack = jnp.any(res.slack, axis=-1) & late
    return jnp.sum(anyslack, axis=-1) / jnp.sum(late, axis=-1)


def peak_tension(res, settle: float = SETTLE):
    """Largest bottom tension of any rope after ``settle`` [N]."""
    late = _late(res, settle)[..., None]
    return jnp.max(jnp.where(late, res.tension_bottom, -jnp.inf), axis=(-2, -1))


# --------------------------------------------------------------------------------------------
# Per-rope extremes, dynamic factor, deviation from the mean (batched and jit-able)
# --------------------------------------------------------------------------------------------

ENDS = ("bottom", "top", "both")


class Extreme(NamedTuple):
    """A per-rope extreme: ``value`` ``(..., k)`` and the ``time`` ``(..., k)`` [s] it occurs."""

    value: jnp.ndarray
    time: jnp.ndarray


def _tension(res, end: str):
    """``(..., steps, k)`` tension [N] at ``end``: "bottom" (x = l), "top" (x = 0) or "both" (the larger)."""
    if end == "bottom":
        return res.tension_bottom
    if end == "top":
        return res.tension_top
    if end == "both":
        return jnp.maximum(res.tension_bottom, res.tension_top)
    raise ValueError(f"end = {end!r} is invalid; it must be one of {', '.join(map(repr, ENDS))}")


def _extreme(x, t, where, largest: bool) -> Extreme:
    """Max (or min) over the time axis -2 of ``x`` ``(..., steps, k)`` where ``where``, and its time."""
    xm = jnp.where(where, x, -jnp.inf if largest else jnp.inf)
    idx = (jnp.argmax if largest else jnp.argmin)(xm, axis=-2)[..., None, :]
    times = jnp.broadcast_to(t[..., :, None], x.shape)
    value = jnp.take_along_axis(xm, idx, axis=-2)[..., 0, :]
    return Extreme(value, jnp.take_along_axis(times, idx, axis=-2)[..., 0, :])


def peak_tension_per_rope(res: Result, settle: float = SETTLE, end: str = "bottom") -> Extreme:
    """Largest tension of each rope after ``settle`` [N] and when [s], each ``(..., k)``.

    Args:
        res: a ``Result`` (fields ``(..., steps, k)``).
        settle: samples before this time [s] are excluded.
        end: "bottom" (at the conveyance, x = l), "top" (at the drum, x = 0, which carries the
            rope weight) or "both" (the larger of the two at each sample).
    """
    return _extreme(_tension(res, end), res.t, _late(res, settle)[..., None], largest=True)


def min_tension(res: Result, settle: float = SETTLE, end: str = "bottom") -> Extreme:
    """Smallest tension of each rope after ``settle`` [N] and when [s], each ``(..., k)``.

    A value <= 0 at the bottom means the rope went slack. ``end`` as `peak_tension_per_rope`.
    """
    return _extreme(_tension(res, end), res.t, _late(res, settle)[..., None], largest=False)


def load_range(res: Result, settle: float = SETTLE, end: str = "bottom") -> jnp.ndarray:
    """Tension range max_t T_i - min_t T_i of each rope after ``settle`` [N], ``(..., k)``."""
    return peak_tension_per_rope(res, settle, end).value - min_tension(res, settle, end).value


class DynamicFactor(NamedTuple):
    """``factor`` ``(..., k)`` [-], its ``time`` ``(..., k)`` [s], and ``went_slack`` ``(..., k)`` bool."""

    factor: jnp.ndarray
    time: jnp.ndarray
    went_slack: jnp.ndarray


def dynamic_factor(
    res: Result,
    params: HoistParams | None = None,
    static_tension: Any = None,
    settle: float = SETTLE,
    end: str = "bottom",
) -> DynamicFactor:
    """Peak tension over the static tension at the same place, per rope: max_t T_i(t) / T_s,i(t) [-].

    Args:
        res: a ``Result`` (fields ``(..., steps, k)``).
        params: ``HoistParams``, used for the default static tension.
        static_tension: the static tension [N]: a scalar, ``(k,)`` or anything broadcasting
            against ``(..., steps, k)``. Default (needs ``params``): at the bottom, the static
            share of the load m_c g / k; at the top, m_c g / k + rho_i g l(t) (the rope weight
            added; it grows with the paid-out length).
        settle: samples before this time [s] are excluded.
        end: "bottom" or "top".

    Returns:
        The factor (1 = static; 2 = twice the static load), the time of the peak ratio, and
        whether the rope went slack after ``settle`` (then the factor includes the snap load of
        re-tightening, see `slack_episodes`).
    """
    if end not in ("bottom", "top"):
        raise ValueError(f"end = {end!r} is invalid; it must be 'bottom' or 'top'")
    if static_tension is None:
        if params is None:
            raise ValueError("dynamic_factor needs params (for m_c g / k) or an explicit static_tension [N]")
        static_tension = params.m_c * params.g / params.n_ropes
        if end == "top":
            static_tension = static_tension + params.rho * params.g * res.length[..., None]
    late = _late(res, settle)[..., None]
    peak = _extreme(_tension(res, end) / static_tension, res.t, late, largest=True)
    return DynamicFactor(peak.value, peak.time, jnp.any(res.slack & late, axis=-2))


class TensionDeviation(NamedTuple):
    """Largest |T_i - mean_j T_j| / mean_j T_j of the bottom tensions after the settling time.

    per_rope, per_rope_time: ``(..., k)`` [-], [s]; overall, time: ``(...)`` [-], [s];
    rope: ``(...)`` index (0-based) of the rope with the overall maximum.
    """

    per_rope: jnp.ndarray
    per_rope_time: jnp.ndarray
    overall: jnp.ndarray
    time: jnp.ndarray
    rope: jnp.ndarray


def tension_deviation(res: Result, settle: float = SETTLE) -> TensionDeviation:
    """Each rope's largest relative deviation from the mean bottom tension, and when [-, s].

    ``overall`` equals `tension_imbalance` (hard).
    """
    T = res.tension_bottom
    mean = rope_mean(T)
    per = _extreme(jnp.abs(T - mean) / mean, res.t, _late(res, settle)[..., None], largest=True)
    rope = jnp.argmax(per.value, axis=-1)

    def pick(x):
        return jnp.take_along_axis(x, rope[..., None], axis=-1)[..., 0]

    return TensionDeviation(per.value, per.time, pick(per.value), pick(per.time), rope)


def breaking_force_of(params: Any, breaking_force: Any = None) -> Any:
    """``breaking_force`` [N] if given, else ``params.breaking_force`` if the parameters have one
    that is set (not None, not all NaN); None when neither is known (no safety factor)."""
    if breaking_force is None:
        breaking_force = getattr(params, "breaking_force", None)
    if breaking_force is not None and bool(np.all(np.isnan(np.asarray(breaking_force, dtype=float)))):
        return None
    return breaking_force


def safety_factor(res: Result, breaking_force: Any, settle: float = SETTLE) -> jnp.ndarray:
    """Rope safety factor: breaking force over the peak tension of each rope [-], ``(..., k)``.

    The peak is taken over both recorded ends (the top carries the rope weight) after ``settle``.

    Args:
        res: a ``Result``.
        breaking_force: the ropes' minimum breaking force [N], a scalar or ``(k,)``. There is
            no default: it is a property of the rope the user specifies.
    """
    if breaking_force is None:
        raise ValueError("safety_factor needs the ropes' breaking force [N] (a scalar or one per rope)")
    return jnp.asarray(breaking_force, dtype=jnp.float64) / peak_tension_per_rope(res, settle, "both").value


def tolerance_units(t_xi: Any, t_kappa: Any, R: Any) -> dict:
    """Dimensionless drum errors (or tolerances) in the units a drum manufacturer uses [mm].

    The drums pay out e = kappa_s R sin(n (l - l0) / R + alpha) + xi (l - l0):

    - ``xi`` is a relative radius error, dR / R = xi: a radius error of xi R, a diameter error
      of 2 xi R, and xi metres of extra rope paid out per metre of travel (1000 xi mm/m);
    - ``kappa_s`` is an out-of-roundness amplitude: the radius varies as R (1 + kappa_s sin(n phi)),
      an amplitude of kappa_s R and a roundness (largest minus smallest radius) of 2 kappa_s R.

    Args:
        t_xi: radius-error coefficient, or a tolerance on it [-] (scalar or array).
        t_kappa: out-of-roundness amplitude, or a tolerance on it [-] (scalar or array).
        R: drum radius [m].

    Returns:
        ``radius_mm``, ``diameter_mm``, ``payout_mm_per_m``, ``out_of_roundness_amplitude_mm`` and
        ``roundness_mm``: floats, or numpy arrays for array input.
    """
    t_xi, t_kappa, R = (np.asarray(x, dtype=float) for x in (t_xi, t_kappa, R))
    out = {
        "radius_mm": 1e3 * t_xi * R,
        "diameter_mm": 2e3 * t_xi * R,
        "payout_mm_per_m": 1e3 * t_xi,
        "out_of_roundness_amplitude_mm": 1e3 * t_kappa * R,
        "roundness_mm": 2e3 * t_kappa * R,
    }
    return {key: (float(v) if v.ndim == 0 else v) for key, v in out.items()}


# Re-exported: the motion and host-side metrics build on the ones above, so they are imported last.
from .metrics_motion import ConveyanceMotion, conveyance_motion  # noqa: E402
from .metrics_summary import ResonanceMargin, SlackEpisodes, resonance_margin, slack_episodes, summary  # noqa: E402

__all__ = [
    "ENDS",
    "SETTLE",
    "SHARPNESS",
    "ConveyanceMotion",
    "DynamicFactor",
    "Extreme",
    "ResonanceMargin",
    "SlackEpisodes",
    "TensionDeviation",
    "breaking_force_of",
    "conveyance_motion",
    "dynamic_factor",
    "imbalance_series",
    "load_range",
    "min_tension",
    "min_tension_ratio",
    "peak_tension",
    "peak_tension_per_rope",
    "resonance_margin",
    "safety_factor",
    "settled",
    "slack_episodes",
    "slack_fraction",
    "summary",
    "tension_deviation",
    "tension_imbalance",
    "tolerance_units",
]
