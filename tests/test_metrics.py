"""Metrics against hand-computed values on synthetic results, and their gradients."""
import jax
import jax.numpy as jnp
import numpy as np

import jaxhoist as jh
from jaxhoist import metrics


class _R:
    def __init__(self, t, T, slack=None):
        self.t, self.tension_bottom = jnp.asarray(t), jnp.asarray(T)
        self.slack = jnp.zeros(self.tension_bottom.shape, bool) if slack is None else jnp.asarray(slack)


def _synthetic():
    t = np.linspace(0, 20, 2001)
    T1 = 100e3 + 8e3 * np.sin(t)
    T2 = 100e3 - 8e3 * np.sin(t) + 30e3 * (t < 2)  # a big start-up transient, excluded by settle
    return _R(t, np.stack([T1, T2], axis=1))


def test_hard_metrics_closed_form():
    r = _synthetic()
    # |T_i - mean| / mean = 8e3 |sin t| / 1e5 after t = 5 s: peak 0.08.
    np.testing.assert_allclose(float(metrics.tension_imbalance(r)), 0.08, rtol=1e-6)
    np.testing.assert_allclose(float(metrics.peak_tension(r)), 108e3, rtol=1e-6)
    np.testing.assert_allclose(float(metrics.min_tension_ratio(r)), 92e3 / 115e3, rtol=1e-6)  # T0 mean 115 kN
    assert float(metrics.slack_fraction(r)) == 0.0


def test_smooth_imbalance_bounds_and_converges():
    r = _synthetic()
    hard = float(metrics.tension_imbalance(r))
    gaps = []
    for s in (1e2, 1e3, 1e4, 1e5):
        soft = float(metrics.tension_imbalance(r, smooth=True, sharpness=s))
        n = int((np.asarray(r.t) >= 5).sum()) * 2
        assert hard - 1e-12 <= soft <= hard + np.log(n) / s
        gaps.append(soft - hard)
    assert gaps[-1] < 1e-4 and np.all(np.diff(gaps) < 0)


def test_metrics_batched_and_differentiable():
    r = _synthetic()
    rb = _R(np.broadcast_to(r.t, (3,) + r.t.shape), np.stack([r.tension_bottom * s for s in (1.0, 1.1, 0.9)]))
    out = np.asarray(metrics.tension_imbalance(rb))
    np.testing.assert_allclose(out, 0.08, rtol=1e-6)  # scale invariant

    def f(a):
        T = r.tension_bottom.at[:, 1].add(a)
        return metrics.tension_imbalance(_R(r.t, T), smooth=True)

    g = float(jax.grad(f)(0.0))
    fd = (float(f(1.0)) - float(f(-1.0))) / 2.0
    np.testing.assert_allclose(g, fd, rtol=1e-3)
