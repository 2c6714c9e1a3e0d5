"""The largest tolerable radius error (`jaxhoist.xi_tolerance`, re-exported by `jaxhoist.design`):
Newton on the smooth metric vs a dense sweep + bisection on the hard one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import design, metrics

# A 10 s horizon keeps CI fast; the full descent is the default of the API and the CLI.
CFG = design.DESIGN_CONFIG.replace(t_end=10.0)
P, PROFILE = jh.HoistParams.paper(), jh.TrapezoidalProfile()


def _hard_imbalance(xis):
    devs = jax.vmap(lambda x: design.radius_error_deviation(x, 0.0, 2))(jnp.asarray(xis))
    return np.asarray(metrics.tension_imbalance(jh.sweep(P, PROFILE, devs, CFG.replace(slack="hard"))))


@pytest.mark.slow
def test_max_tolerable_xi_agrees_with_sweep_and_bisection():
    res = design.max_tolerable_xi(0.10, kappa_s=0.0, config=CFG)
    assert res.feasible and res.iterations <= 8
    grid = np.linspace(0.0, 4e-4, 5)
    imb = _hard_imbalance(grid)
    assert np.all(np.diff(imb) > 0)
    j = int(np.argmax(imb > 0.10))
    lo, hi = grid[j - 1], grid[j]
    # Multisection on the hard metric, five points a round in the grid's compiled batch:
    # bracket 1e-4 / 6^3 < 5e-7 (< 0.5 % of xi).
    for _ in range(3):
        inner = np.linspace(lo, hi, 7)[1:-1]
        within = int(np.sum(_hard_imbalance(inner) <= 0.10))  # increasing in xi: the first ones
        lo, hi = [lo, *inner][within], [*inner, hi][within]
    ref = 0.5 * (lo + hi)
    assert abs(res.xi - ref) <= 0.01 * ref, (res.xi, ref)
    # The same Newton on superposed basis responses (slack off: the model is linear in xi):
    # the same iterates to round-off, without a forward-mode descent.
    basis = design.basis_responses(P, PROFILE, CFG)
    fast = design.max_tolerable_xi(0.10, kappa_s=0.0, config=CFG, basis=basis)
    assert fast.iterations == res.iterations
    np.testing.assert_allclose(fast.xi, res.xi, rtol=1e-9)
    np.testing.assert_allclose([v for _, v in fast.history], [v for _, v in res.history], rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match='slack = "off"'):
        design.max_tolerable_xi(0.10, config=CFG.replace(slack="hard"), basis=basis)


def test_infeasible_limit_is_reported():
    cfg = CFG.replace(t_end=10.0)
    res = design.max_tolerable_xi(0.005, kappa_s=1e-3, config=cfg)
    assert not res.feasible and res.xi is None and "xi = 0" in res.message
    assert res.imbalance_at_zero > 0.005


def test_a_settling_time_past_the_run_is_refused_before_compiling():
    # Inside the compiled search the metric cannot check its window (its times are traced):
    # the search checks it first, for both paths, instead of reporting a feasible xi_max.
    for basis in (None, object()):
        with pytest.raises(ValueError, match="settle = 5 s leaves no samples: the run ends at t = 4 s"):
            design.max_tolerable_xi(0.10, config=CFG.replace(t_end=4.0), basis=basis)


def test_the_search_checks_its_inputs_and_finds_split_while_the_profile_is_concrete(monkeypatch):
    # Inside the search's program the profile is traced: `simulate`'s checks and its choice of
    # the split branch happen before, on the concrete profile (`xi_tolerance.descent_config`).
    from jaxhoist import xi_tolerance
    from jaxhoist.limits import LimitError

    seen = []

    def fake(xi, params, profile, kappa_s, **static):
        seen.append(static)
        return jnp.float64(0.0), jnp.float64(1.0)

    monkeypatch.setattr(xi_tolerance, "imbalance_slope", fake)
    design.max_tolerable_xi(0.10, config=CFG, max_iter=2)
    assert seen[0]["split"] is False and seen[0]["config"].t_end == 10.0 and seen[0]["settle"] == 5.0
    off_grid = jh.TrapezoidalProfile(
        l0=30.0, l_max=131.0, v_max=16.0, a_max=3.3
    )  # a(t) jumps at 4.848... s, off the grid
    design.max_tolerable_xi(0.10, profile=off_grid, config=CFG, max_iter=2)
    assert seen[-1]["split"] is True
    with pytest.raises(LimitError):  # a run of 1e9 s steps is refused, as by `simulate`
        design.max_tolerable_xi(0.10, config=CFG.replace(t_end=1e9), max_iter=2)
    assert len(seen) == 6  # f(0) and two steps for each of the two searches that ran
