"""Tolerance design: Newton on the smooth metric vs a dense sweep + bisection on the hard one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import design

# A 10 s horizon keeps CI fast; the full descent is the default of the API and the CLI.
CFG = design.DESIGN_CONFIG.replace(t_end=10.0)
P, PROFILE = jh.HoistParams.paper(), jh.TrapezoidalProfile()


def test_scaled_basis_equals_the_unit_basis_and_falls_back_when_slack(monkeypatch):
    # The basis of 1e-5 deviations under the full model, scaled to unit size, against unit
    # deviations with the ropes held tight (slack "off", exactly linear): the same responses.
    from jaxhoist import superposition

    unit = jh.sweep(P, PROFILE, superposition.basis_deviations(2), CFG.replace(slack="off"))
    scaled = design.basis_responses(P, PROFILE, CFG)
    T, S = np.asarray(unit.tension_bottom), np.asarray(scaled.tension_bottom)
    assert S.shape == T.shape == (7, T.shape[1], 2)
    dT, dS = T[1:] - T[:1], S[1:] - S[:1]
    assert np.abs(dS - dT).max() <= 1e-9 * np.abs(dT).max()  # measured 1.4e-11 (round-off / 1e-5)
    np.testing.assert_allclose(S[0], T[0], rtol=1e-12)  # measured 4e-14 ("hard" and "off" when tight)
    # Deviations large enough to slacken a rope: the basis falls back to the runs held tight.
    monkeypatch.setattr(superposition, "BASIS_SCALE", 0.05)
    fallback = design.basis_responses(P, PROFILE, CFG)
    np.testing.assert_array_equal(np.asarray(fallback.tension_bottom), T)


def test_superpose_is_the_linear_combination_of_the_basis():
    # An independent statement of the superposition formula (einsum over the 3k unit responses).
    k, steps, S = 3, 17, 5
    rng = np.random.default_rng(0)
    T = rng.normal(size=(3 * k + 1, steps, k))
    xi, kappa, alpha = rng.normal(size=(S, k)), rng.uniform(size=(S, k)), rng.uniform(0, 6.3, size=(S, k))
    basis = design.TensionHistory(np.zeros((3 * k + 1, steps)), jnp.asarray(T))
    d = T[1:] - T[0]
    coef = np.concatenate([xi, kappa * np.cos(alpha), kappa * np.sin(alpha)], axis=1)  # (S, 3k)
    want = T[0] + np.einsum("sj,jtr->str", coef, d)
    got = design.superpose(basis, jnp.asarray(xi), jnp.asarray(kappa), jnp.asarray(alpha))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-12)


def test_superposition_is_exact_and_allocation_feasible():
    cfg = CFG.replace(t_end=10.0)
    alloc = design.allocate_tolerances(0.10, samples=32, config=cfg, steps=100, verify=4, confidence=None)
    assert alloc.t_xi > 0 and alloc.t_kappa > 0
    np.testing.assert_allclose(alloc.p95, 0.10, rtol=1e-6)  # active constraint at the optimum
    assert alloc.verify_max_abs_error < 1e-9  # superposed = re-simulated (tight ropes)
    # The optimisation's history: (step, cost, P95) every 25 steps and at the last.
    assert [h[0] for h in alloc.history] == [0, 25, 50, 75, 99]
    assert all(isinstance(c, float) and isinstance(v, float) for _, c, v in alloc.history)
    # A fresh sample 16x larger: its P95 is within sampling error of the design value (the
    # standard error of a P95 from 32 draws is ~15 % of the spread of the imbalance).
    assert abs(alloc.fresh_p95 - alloc.p95) < 0.03
    # Cost optimality: moving along the constraint (more radius, less roundness or the
    # reverse) can only cost more.
    basis = design.basis_responses(P, PROFILE, cfg)
    draws = design.uniform_draws(jax.random.PRNGKey(0), 32, 2)
    cost = lambda a, b: 1.0 / a + 1.0 / b
    for f in (0.8, 1.25):
        a = alloc.t_xi * f
        lo, hi = 1e-8, 1e-2  # the largest t_kappa that stays feasible with t_xi = a
        for _ in range(50):
            mid = np.sqrt(lo * hi)
            p = float(design.sample_p95(basis, a, mid, draws)[0])
            lo, hi = (mid, hi) if p <= 0.10 else (lo, mid)
        assert cost(a, lo) >= alloc.cost * (1 - 1e-3)


def test_draw_sets_are_the_uniform_draws_of_their_seeds():
    # allocate_tolerances draws its three samples in one compiled call: bit for bit the draws
    # of seed, seed + 1, seed + 2, each alone (an empty set included).
    from jaxhoist import superposition

    sets = superposition.draw_sets(5, (32, 0, 7), 3)
    for i, n in enumerate((32, 0, 7)):
        alone = design.uniform_draws(jax.random.PRNGKey(5 + i), n, 3)
        for got, want in zip(sets[i], alone):
            assert got.shape == (n, 3)
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert float(np.abs(np.asarray(sets[0][0][:7]) - np.asarray(sets[2][0])).max()) > 0  # other seeds differ


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"limit": 1.5}, "limit"),
        ({"c_xi": 0.0}, "c_xi"),
        ({"samples": 10}, "samples"),
        ({"confidence": 1.0}, "confidence"),
        ({"verify": -1}, "verify"),
        ({"verify": 2.5}, "verify"),
        ({"seed": 1.5}, "seed"),
        ({"seed": "1"}, "seed"),
        ({"seed": True}, "seed"),
        ({"seed": 2**63 - 2}, "seed"),  # seed + 2 would overflow the int64 key
        ({"samples": 100_001}, "samples"),  # limits.MAX_DESIGNS
    ],
)
def test_allocate_tolerances_refuses_bad_arguments_before_simulating(kwargs, name, monkeypatch):
    monkeypatch.setattr(design, "basis_responses", lambda *a, **k: pytest.fail("reached the basis runs"))
    with pytest.raises(ValueError, match=f"^{name} = "):
        design.allocate_tolerances(**kwargs)


class _Reached(Exception):
    pass


@pytest.mark.parametrize(
    "kwargs", [{"seed": np.int64(3)}, {"seed": jnp.int32(3)}, {"samples": np.int64(64), "verify": np.int64(0)}]
)
def test_allocate_tolerances_takes_integer_scalars_and_draws_its_three_samples(kwargs, monkeypatch):
    # Valid integer types pass the checks; the samples drawn are the design sample (seed), the
    # verification drums (seed + 1) and the fresh sample 16x the design's (seed + 2).
    calls = []

    def draws(seed, sizes, k):
        calls.append((int(seed), sizes, k))
        raise _Reached

    monkeypatch.setattr(design, "draw_sets", draws)
    basis = design.TensionHistory(np.zeros((7, 3)), np.zeros((7, 3, 2)))  # the drawing comes first
    with pytest.raises(_Reached):
        design.allocate_tolerances(basis=basis, **kwargs)
    samples, verify = int(kwargs.get("samples", 64)), int(kwargs.get("verify", 16))
    assert calls == [(int(kwargs.get("seed", 0)), (samples, verify, 16 * samples), 2)]


def test_bound_rank_against_the_binomial():
    from scipy.stats import binom

    for n in (59, 64, 100, 400):
        r = design.bound_rank(n)
        assert binom.cdf(r - 1, n, 0.95) >= 0.95 > binom.cdf(r - 2, n, 0.95)
    assert design.bound_rank(64) == 64  # the sample maximum
    with pytest.raises(ValueError, match="samples >= 59"):
        design.bound_rank(58)


def test_allocation_on_the_confidence_bound_holds_on_fresh_drums():
    cfg = CFG.replace(t_end=10.0)
    alloc = design.allocate_tolerances(0.10, samples=64, config=cfg, steps=100, verify=0)
    assert alloc.confidence == 0.95 and alloc.bound_rank == 64
    np.testing.assert_allclose(alloc.p95_bound, 0.10, rtol=1e-6)  # the bound is the active constraint
    assert alloc.p95 < alloc.p95_bound  # the sample P95 sits below its bound
    assert alloc.fresh_p95 <= 0.10  # and a fresh sample 16x larger stays within the limit


def test_sample_p95_is_the_order_statistic_and_its_derivative():
    # A synthetic basis (no simulation): the value is the quantile (or order statistic) of the
    # drums' values, and its derivative - taken on the one or two drums it picks - is that of
    # jnp.quantile over all drums, and agrees with central differences.
    k, steps, S = 2, 120, 25
    rng = np.random.default_rng(1)
    T = 1e5 * (1.0 + 0.02 * rng.normal(size=(3 * k + 1, steps, k)))
    basis = design.TensionHistory(jnp.broadcast_to(jnp.linspace(0.0, 12.0, steps), (3 * k + 1, steps)), jnp.asarray(T))
    draws = design.uniform_draws(jax.random.PRNGKey(3), S, k)
    x = jnp.array([2e-3, 5e-3])
    p95 = jax.jit(design.sample_p95, static_argnames=("smooth", "q", "rank"))
    for kw in ({}, {"q": 0.5}, {"rank": 24}, {"smooth": False}):
        value, values = p95(basis, x[0], x[1], draws, **kw)
        want = np.sort(values)[kw["rank"] - 1] if "rank" in kw else np.quantile(values, kw.get("q", 0.95))
        np.testing.assert_allclose(float(value), want, rtol=1e-15)
    f = lambda x, **kw: p95(basis, x[0], x[1], draws, **kw)[0]
    over_all = lambda x: jnp.quantile(p95(basis, x[0], x[1], draws)[1], 0.95)
    for kw in ({}, {"rank": 24}):
        g = jax.jacfwd(lambda x, kw=kw: f(x, **kw))(x)
        h = 1e-5 * x  # round-off of the differences ~1e-10 of the slope
        fd = [(f(x + h[i] * e, **kw) - f(x - h[i] * e, **kw)) / (2 * h[i]) for i, e in enumerate(jnp.eye(2))]
        np.testing.assert_allclose(np.asarray(g), np.asarray(fd), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(jax.jacfwd(f)(x)), np.asarray(jax.jacfwd(over_all)(x)), rtol=1e-12)
    nan_draws = (draws[0].at[3, 0].set(jnp.nan), draws[1], draws[2])
    assert np.isnan(float(p95(basis, x[0], x[1], nan_draws)[0]))


def test_reported_values_are_the_three_sample_p95_in_one_call():
    # One compiled call for what allocate_tolerances reports: the same numbers as the three
    # separate sample_p95 evaluations (design sample smooth, fresh and verification hard).
    from jaxhoist.superposition import reported_values

    k, steps = 2, 90
    rng = np.random.default_rng(4)
    T = 1e5 * (1.0 + 0.02 * rng.normal(size=(3 * k + 1, steps, k)))
    basis = design.TensionHistory(jnp.broadcast_to(jnp.linspace(0.0, 9.0, steps), (3 * k + 1, steps)), jnp.asarray(T))
    draws, vd, fresh = design.draw_sets(7, (20, 5, 40), k)
    t_xi, t_kappa = 2e-3, 4e-3
    p, f, v = reported_values(basis, t_xi, t_kappa, draws, fresh, vd, 1.0)
    np.testing.assert_allclose(float(p), float(design.sample_p95(basis, t_xi, t_kappa, draws, 1.0)[0]), rtol=1e-12)
    hard = design.sample_p95(basis, t_xi, t_kappa, fresh, 1.0, smooth=False)[0]
    np.testing.assert_allclose(float(f), float(hard), rtol=1e-12)
    hard_v = design.sample_p95(basis, t_xi, t_kappa, vd, 1.0, smooth=False)[1]
    np.testing.assert_allclose(np.asarray(v), np.asarray(hard_v), rtol=1e-12)
    none = design.draw_sets(7, (0,), k)[0]
    assert reported_values(basis, t_xi, t_kappa, draws, fresh, none, 1.0)[2].shape == (0,)
