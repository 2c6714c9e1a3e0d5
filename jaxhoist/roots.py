"""Largest feasible value of a scalar design variable: safeguarded Newton with exact slopes.

Shared by the tolerance searches (`jaxhoist.xi_tolerance.max_tolerable_xi`,
`jaxhoist.stroke_design.max_stroke_xi`): f(x) is a simulated metric minus its limit, increasing
in x, differentiable by ``jax.jvp`` through the whole simulation. The searches give
`largest_feasible` the value and slope of f from one forward-mode program per configuration
(`slope_program`), compiled once and reused by every evaluation and every call.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .compilation import LazyJit


class Root(NamedTuple):
    """Result of `largest_feasible`.

    x: the largest feasible value found; f0: f(0); iterations; history: list of (x, f(x));
    status: "infeasible" (f(0) > 0), "x_max" (f <= 0 up to ``x_max``) or "found".
    """

    x: float
    f0: float
    iterations: int
    history: list
    status: str


def slope_program(fn: Callable, static_argnames: tuple[str, ...] = ()) -> LazyJit:
    """``(x, *args, **static) -> (fn(x, *args, **static), d fn / dx)`` (forward mode) as one
    program, compiled with the options of programs that compile longer than they run
    (`jaxhoist.compilation.LazyJit`): over a full descent the forward-mode program then takes
    about a quarter of the compile memory at the same run time. Define it once, at module
    level, so that every call with inputs of the same shapes reuses it; ``fn`` is traced, so
    checks that need concrete values (e.g. `jaxhoist.metrics.settled`) do not run inside it:
    run them before. Static arguments are passed by keyword; the result is two 0-d arrays.
    """

    def value_and_slope(x, *args, **static):
        return jax.jvp(lambda y: fn(y, *args, **static), (x,), (jnp.ones_like(x),))

    value_and_slope.__name__ = f"slope_of_{getattr(fn, '__name__', 'f')}"
    return LazyJit(value_and_slope, static_argnames=static_argnames)


def program_slopes(program: LazyJit, limit: float, *args, **static) -> Callable:
    """``x -> (f(x) - limit, f'(x))`` as floats from a `slope_program` called on float64 ``x``
    and the search's other inputs ``args`` (static arguments by keyword): what
    `largest_feasible` takes."""

    def value_and_slope(x):
        val, slope = program(jnp.float64(x), *args, **static)
        return float(val) - limit, float(slope)

    return value_and_slope


def eager_slopes(f: Callable) -> Callable:
    """``x -> (f(x), f'(x))`` as floats by ``jax.jvp`` of ``f`` (a cheap, jitted ``f``)."""

    def value_and_slope(x):
        val, slope = jax.jvp(f, (jnp.float64(x),), (jnp.float64(1.0),))
        return float(val), float(slope)

    return value_and_slope


def largest_feasible(value_and_slope: Callable, x_max: float, rtol: float, max_iter: int, scale: float) -> Root:
    """Largest x in [0, ``x_max``] with f(x) <= 0, for an increasing f.

    Newton steps from exact slopes, kept inside a bracket [lo, hi] with f(lo) <= 0 < f(hi)
    and replaced by bisection when they leave it; until an upper bracket is found the step at
    most doubles x. Stops when the bracket or the step is below ``rtol`` relative, or |f| <
    ``rtol`` * ``scale`` (the size of the limit f is measured against).

    Args:
        value_and_slope: ``x -> (f(x), f'(x))`` as floats, for a float x (`eager_slopes`, or
            `program_slopes` of a `slope_program`).
        x_max: Upper end of the search [units of x]. rtol: Relative tolerance.
        max_iter: Most evaluations after f(0). scale: Scale of f for the |f| test.
    """

    f0, s0 = value_and_slope(0.0)
    history = [(0.0, f0)]
    if f0 > 0:
        return Root(0.0, f0, 1, history, "infeasible")
    lo, hi = 0.0, None
    x, fx, sx = 0.0, f0, s0
    it = 0
    for it in range(1, max_iter + 1):
        step_ok = sx > 0
        cand = x - fx / sx if step_ok else None
        if hi is None:
            cand = cand if (cand is not None and 0 < cand <= x_max) else (2 * x if x > 0 else x_max / 100)
            cand = min(cand, x_max)
        elif cand is None or not (lo < cand < hi):
            cand = 0.5 * (lo + hi)
        prev, x = x, cand
        fx, sx = value_and_slope(x)
        history.append((x, fx))
        if fx <= 0:
            lo = x
        else:
            hi = x
        if hi is None and x >= x_max and fx <= 0:
            return Root(x_max, f0, it, history, "x_max")
        width = (hi - lo) if hi is not None else math.inf
        if abs(fx) < rtol * scale or width < rtol * max(x, 1e-12) or abs(x - prev) < rtol * max(x, 1e-12):
            break
    return Root(float(x), f0, it, history, "found")
