"""Reverse-mode gradients through the checkpointed scan against central finite differences (and
forward mode against reverse mode over a full descent)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import metrics

P, PROFILE = jh.HoistParams.paper(), jh.TrapezoidalProfile()


def _run(cfg, xi=5e-4, kappa=1e-3, alpha=0.0, m_c=20e3, qa=1.746e8):
    dev = jh.DriveDeviation(kappa_s=kappa, lobes=jnp.array([1.0, 2.0]), alpha=alpha, xi=jnp.stack([0.0 * xi, xi]))
    return jh.simulate(P.replace(m_c=m_c, Qa=qa), PROFILE, dev, cfg)


def _metric(cfg, **kwargs):
    return metrics.tension_imbalance(_run(cfg, **kwargs), smooth=True, sharpness=1e3)


def test_grad_matches_central_differences_tight():
    # One compiled gradient with respect to five parameters of different kinds (deviation,
    # conveyance, rope) against central differences of one compiled forward run.
    cfg = jh.SolverConfig(t_end=6.0, record_every=10, slack="off")  # > the 5 s settling time
    names = ("xi", "kappa", "alpha", "m_c", "qa")
    x0 = (5e-4, 1e-3, 0.3, 20e3, 1.746e8)
    steps = (1e-7, 1e-7, 1e-5, 1.0, 1e3)
    f = jax.jit(lambda *xs: _metric(cfg, **dict(zip(names, xs))))
    grads = jax.grad(f, argnums=tuple(range(len(names))))(*x0)
    for i, (name, h) in enumerate(zip(names, steps)):
        up, down = list(x0), list(x0)
        up[i] += h
        down[i] -= h
        fd = (float(f(*up)) - float(f(*down))) / (2 * h)
        assert abs(float(grads[i]) - fd) <= 1e-5 * abs(fd), (name, float(grads[i]), fd)


def test_grad_with_smooth_slack_through_slack_episode():
    # xi = 0.0015 slackens rope 2 from ~12 s: a 15 s run crosses the slack onset.
    cfg = jh.SolverConfig(t_end=15.0, record_every=10, slack="smooth", temperature=0.01)
    f = lambda x: _metric(cfg, xi=x)
    x0 = 1.5e-3
    # The run that f differentiates (and its program, which the differences below reuse).
    r = _run(cfg, xi=x0)
    assert np.asarray(r.slack).any()
    g = float(jax.grad(f)(x0))
    # The stiff contact makes the metric strongly curved in xi: central differences converge
    # to the AD gradient only as h -> 0 (measured: 4% off at h = 1e-6, 0.2% at 2e-7, 5e-6 at 1e-8).
    fd = [(float(f(x0 + h)) - float(f(x0 - h))) / (2 * h) for h in (2e-7, 1e-8)]
    assert abs(g - fd[1]) <= 1e-4 * abs(fd[1]), (g, fd)
    assert abs(g - fd[1]) < abs(g - fd[0])


@pytest.mark.slow
def test_checkpoint_modes_store_what_they_say_and_agree():
    # XLA's buffer sizes of the compiled reverse programs over 3000 records (6 s, past the 5 s
    # the imbalance leaves out): "records" stores about a state per record (at least half of
    # 3000 states; measured 0.84), "segments" ~2 sqrt(records) states and one segment's
    # records (at most 0.4 of what "records" stores; measured 0.22).
    from jaxhoist.driver import start

    cfg = jh.SolverConfig(n_elements=2, dt=2e-3, t_end=6.0, record_every=1, slack="off")
    state, _ = jax.eval_shape(lambda: start(P, PROFILE, jh.DriveDeviation(), cfg))
    state_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(state))
    grad, temp = {}, {}
    for mode in ("records", "segments"):
        c = cfg.replace(checkpoint=mode)
        compiled = jax.jit(jax.grad(lambda x, c=c: _metric(c, xi=x))).lower(5e-4).compile()
        temp[mode] = compiled.memory_analysis().temp_size_in_bytes
        grad[mode] = float(compiled(5e-4))
    assert temp["records"] >= 0.5 * 3000 * state_bytes, (temp, state_bytes)
    assert temp["segments"] <= 0.4 * temp["records"], temp
    # The same derivative of the same arithmetic, recomputed once or twice: round-off apart.
    assert abs(grad["records"] - grad["segments"]) <= 1e-10 * abs(grad["segments"]), grad


@pytest.mark.slow
def test_grad_full_descent():
    cfg = jh.SolverConfig(record_every=10, slack="off")
    f = lambda x: _metric(cfg, xi=x)
    x0, h = 1e-4, 1e-7
    g = float(jax.grad(f)(x0))
    fd = (float(f(x0 + h)) - float(f(x0 - h))) / (2 * h)
    assert abs(g - fd) <= 1e-5 * abs(fd), (g, fd)
    # Forward mode (the one the docs recommend for one input) is the same derivative of the
    # same arithmetic: it agrees with reverse mode to round-off, not to the differences' 1e-5.
    g_fwd = float(jax.jacfwd(f)(x0))
    assert abs(g_fwd - g) <= 1e-10 * abs(g), (g_fwd, g)
