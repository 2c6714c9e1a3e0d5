"""Equaliser stroke design: the largest radius error whose cylinders stay within their stroke.

With a tension equaliser (docs/equaliser.md) a drum radius error xi no longer shows as a
tension imbalance while the cylinders have stroke left: it is taken up as piston travel
y_i. `max_stroke_xi` finds the largest xi (rope 2) whose peak |y_i| stays within the stroke,
by the same safeguarded Newton as `jaxhoist.xi_tolerance.max_tolerable_xi`
(`jaxhoist.roots.largest_feasible`, exact ``jax.jvp`` slopes through the simulation).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from . import equaliser as eqm
from .motion import TrapezoidalProfile
from .params import HoistParams
from .roots import largest_feasible, program_slopes, slope_program
from .solver import SolverConfig
from .superposition import DESIGN_CONFIG
from .xi_tolerance import descent, descent_config


class StrokeTolerance(NamedTuple):
    """Result of `max_stroke_xi`.

    xi: largest radius-error coefficient of rope 2 [-] (None when even xi = 0 uses more than
    the stroke); feasible; stroke_at_zero: peak |y| at xi = 0 [m]; iterations; history: list
    of (xi, peak |y| [m]); stroke: the allowance stroke - margin [m]; message: a sentence.
    """

    xi: float | None
    feasible: bool
    stroke_at_zero: float
    iterations: int
    history: list
    stroke: float
    message: str


def peak_stroke(xi, params, profile, kappa_s, config: SolverConfig, split: bool):
    """The peak cylinder stroke max_t,i |y_i| [m] of a `jaxhoist.xi_tolerance.descent` with
    radius error ``xi`` [-] on rope 2 and drums of out-of-roundness ``kappa_s`` [-]."""
    return eqm.peak_stroke(descent(xi, params, profile, kappa_s, config, split))


#: Value and xi-slope of `peak_stroke`: one program per configuration and split (by keyword).
stroke_slope = slope_program(peak_stroke, static_argnames=("config", "split"))


def max_stroke_xi(
    params: HoistParams,
    stroke: float | None = None,
    kappa_s: float = 0.0,
    profile=None,
    config: SolverConfig = DESIGN_CONFIG,
    margin: float = 0.0,
    xi_max: float = 0.01,
    rtol: float = 1e-4,
    max_iter: int = 30,
) -> StrokeTolerance:
    """Largest xi (rope 2) whose equaliser cylinders stay within ``stroke - margin`` [m]:
    max_t,i |y_i| <= stroke - margin.

    The run has the stops out of reach (`jaxhoist.equaliser.unlimited`), so the peak stroke
    is the demand of a cylinder without stops; with tight ropes and kappa_s = 0 it is linear
    in xi and one Newton step is exact.

    Args:
        params: Hoist parameters with an equaliser.
        stroke: Allowed half-stroke [m] (default: the equaliser's smallest).
        kappa_s: Out-of-roundness of every drum [-]. profile: Motion (default: the paper's).
        config: Solver settings. margin: Stroke kept in reserve [m].
        xi_max: Upper end of the search [-]. rtol: Relative tolerance. max_iter: Iterations.

    Raises:
        ValueError: Without an equaliser, or when stroke - margin <= 0.
    """
    if params.equaliser is None:
        raise ValueError("max_stroke_xi needs params with an equaliser (HoistParams(..., equaliser=jh.Equaliser(...)))")
    allowed = float(jnp.min(params.equaliser.stroke) if stroke is None else stroke) - margin
    if not allowed > 0:
        raise ValueError(f"stroke - margin = {allowed:g} m must be > 0")
    profile = TrapezoidalProfile() if profile is None else profile
    free = eqm.unlimited(params)
    fixed, split = descent_config(free, profile, kappa_s, config)

    value_and_slope = program_slopes(
        stroke_slope, allowed, free, profile, jnp.float64(kappa_s), config=fixed, split=split
    )
    root = largest_feasible(value_and_slope, xi_max, rtol, max_iter, allowed)
    history = [(x, v + allowed) for x, v in root.history]
    at_zero = root.f0 + allowed
    if root.status == "infeasible":
        msg = f"even xi = 0 needs {1e3 * at_zero:.1f} mm of stroke > {1e3 * allowed:.1f} mm"
        return StrokeTolerance(None, False, at_zero, 1, history, allowed, msg)
    xi = root.x
    msg = (
        f"xi <= {xi:.4g} keeps the equaliser within {1e3 * allowed:.1f} mm of stroke "
        f"(radius error of {1e3 * xi * float(params.R):.3f} mm on R = {float(params.R):g} m)"
        + (f"; up to xi_max = {xi_max:g}" if root.status == "x_max" else "")
    )
    return StrokeTolerance(xi, True, at_zero, root.iterations, history, allowed, msg)
