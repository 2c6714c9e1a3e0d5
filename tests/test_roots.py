"""The safeguarded Newton search of the tolerance designs (`jaxhoist.roots`)."""

import math

import jax.numpy as jnp
import pytest

from jaxhoist import compilation, roots


def test_largest_feasible_finds_closed_form_roots():
    # f(x) = x^2 - 0.25: the root 0.5, approached by Newton from the doubling phase.
    r = roots.largest_feasible(lambda x: x**2 - 0.25, 1.0, 1e-10, 40, 0.25)
    assert r.status == "found" and math.isclose(r.x, 0.5, rel_tol=1e-9)
    assert r.history[0] == (0.0, -0.25) and r.f0 == -0.25
    # A kink Newton cannot cross in one step (slope 0 below 0.3): bisection keeps the bracket.
    r = roots.largest_feasible(lambda x: jnp.maximum(x - 0.3, 0.0) * 10.0 - 1.0, 2.0, 1e-10, 80, 1.0)
    assert r.status == "found" and math.isclose(r.x, 0.4, rel_tol=1e-8)
    assert roots.largest_feasible(lambda x: x + 1.0, 1.0, 1e-6, 10, 1.0).status == "infeasible"
    r = roots.largest_feasible(lambda x: x - 5.0, 1.0, 1e-6, 10, 1.0)
    assert r.status == "x_max" and r.x == 1.0


def test_the_search_compiles_with_the_quick_options(monkeypatch):
    # One program for every evaluation, compiled with `compilation.jit_quick`: an option XLA
    # refuses shows that the search's program takes them.
    monkeypatch.setattr(compilation, "quick_options", lambda: {"xla_no_such_option_anywhere": True})
    with pytest.raises(Exception, match="xla_no_such_option_anywhere"):
        roots.largest_feasible(lambda x: x - 0.5, 1.0, 1e-6, 10, 1.0)
