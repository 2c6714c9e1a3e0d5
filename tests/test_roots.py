"""The safeguarded Newton search of the tolerance designs (`jaxhoist.roots`)."""

import math

import jax
import jax.numpy as jnp
import pytest

from jaxhoist import compilation, roots


def _floats(program):
    return lambda x: tuple(float(v) for v in program(jnp.float64(x)))


def test_newton_steps_from_exact_slopes():
    # Linear f: one exact Newton step from f(0).
    r = roots.largest_feasible(roots.eager_slopes(lambda x: 2.0 * x - 0.3), 1.0, 1e-12, 10, 1.0)
    assert r.status == "found" and r.iterations == 1 and math.isclose(r.x, 0.15, rel_tol=1e-14)
    # x^2 - 0.2 (a root bisection would not hit exactly): Newton's quadratic convergence, from
    # the doubling phase; bisection alone would need ~35 halvings for 1e-10.
    r = roots.largest_feasible(roots.eager_slopes(lambda x: x**2 - 0.2), 1.0, 1e-10, 40, 0.2)
    assert r.status == "found" and r.iterations <= 12 and math.isclose(r.x, math.sqrt(0.2), rel_tol=1e-9)
    assert r.history[0] == (0.0, -0.2) and r.f0 == -0.2


def test_bracket_and_end_cases():
    # A kink Newton cannot see past (slope 0 below 0.3): the bracket and bisection find 0.4.
    kink = roots.eager_slopes(lambda x: jnp.maximum(x - 0.3, 0.0) * 10.0 - 1.0)
    r = roots.largest_feasible(kink, 2.0, 1e-10, 80, 1.0)
    assert r.status == "found" and math.isclose(r.x, 0.4, rel_tol=1e-8)
    assert roots.largest_feasible(roots.eager_slopes(lambda x: x + 1.0), 1.0, 1e-6, 10, 1.0).status == "infeasible"
    r = roots.largest_feasible(roots.eager_slopes(lambda x: x - 5.0), 1.0, 1e-6, 10, 1.0)
    assert r.status == "x_max" and r.x == 1.0


def test_slope_program_is_traced_once_for_every_evaluation_and_call():
    traced = []

    def f(x, a):
        traced.append(1)
        return x**3 + a * x - 1.0

    program = roots.slope_program(f)
    vs = lambda x: tuple(float(v) for v in program(jnp.float64(x), jnp.float64(0.5)))
    first = roots.largest_feasible(vs, 2.0, 1e-12, 40, 1.0)
    second = roots.largest_feasible(vs, 3.0, 1e-12, 40, 1.0)
    assert math.isclose(first.x, second.x, rel_tol=1e-12) and abs(first.x**3 + 0.5 * first.x - 1.0) < 1e-12
    assert len(traced) == 1 and first.iterations + second.iterations > 4  # one trace, many evaluations
    # Inside a user's trace the program is part of the user's (no options of its own).
    assert float(jax.jit(lambda x: program(x, jnp.float64(0.5))[1])(1.0)) == pytest.approx(3.5)


def test_the_slope_program_compiles_with_the_quick_options(monkeypatch):
    # An option XLA refuses shows that the search's program takes them (`jaxhoist.compilation`).
    monkeypatch.setattr(compilation, "quick_options", lambda: {"xla_no_such_option_anywhere": True})
    program = roots.slope_program(lambda x: x - 0.5)
    with pytest.raises(jax.errors.JaxRuntimeError, match="xla_no_such_option_anywhere"):
        roots.largest_feasible(_floats(program), 1.0, 1e-6, 10, 1.0)
