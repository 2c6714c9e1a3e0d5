"""Scalar design metrics of a simulated descent (tension imbalance, slack, peaks).

Every metric accepts a single ``Result`` (fields ``(steps, k)``) or a batched one (leading
batch axes ``(..., steps, k)``) and returns an array of the batch shape. Samples before
``settle`` [s] are excluded (the start-up transient from the static state).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

#: Default settling time excluded from the metrics [s].
SETTLE = 5.0
#: Default sharpness of the smooth maximum (log-sum-exp) [1 / unit of the metric].
SHARPNESS = 1e4


def _late(res, settle):
    late = res.t >= settle  # (..., steps)
    if not isinstance(res.t, jax.core.Tracer) and not bool(jnp.all(jnp.any(late, axis=-1))):
        raise ValueError(f"settle = {settle:g} s leaves no samples: the run ends at t = {float(jnp.max(res.t)):g} s")
    return late


def _smooth_max(x, where, sharpness, axis):
    """log-sum-exp maximum over ``axis``; exceeds the true max by at most log(count)/sharpness."""
    m = jax.lax.stop_gradient(jnp.max(jnp.where(where, x, -jnp.inf), axis=axis, keepdims=True))
    z = jnp.where(where, jnp.exp(sharpness * (x - m)), 0.0)
    return jnp.squeeze(m, axis) + jnp.log(jnp.sum(z, axis=axis)) / sharpness


def imbalance_series(res):
    """max_i |T_i - mean_j T_j| / mean_j T_j of the bottom tensions, shape ``(..., steps)``."""
    T = res.tension_bottom
    mean = jnp.mean(T, axis=-1, keepdims=True)
    return jnp.max(jnp.abs(T - mean), axis=-1) / jnp.squeeze(mean, -1)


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
    mean = jnp.mean(T, axis=-1, keepdims=True)
    dev = jnp.sqrt((T - mean) ** 2 + (1e-9 * mean) ** 2) / mean  # smooth |.| at 0
    k = T.shape[-1]
    flat = dev.reshape(dev.shape[:-2] + (-1,))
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
