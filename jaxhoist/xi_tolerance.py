"""The largest tolerable radius error of one drum: ``max_tolerable_xi``.

A safeguarded Newton iteration (`jaxhoist.roots.largest_feasible`) on the smooth
tension-imbalance metric, with exact derivatives by forward-mode differentiation
(``jax.jvp``) through the whole descent, or, given the basis responses of the same tight case,
on their exact superposition (`jaxhoist.superposition`). `jaxhoist.design` re-exports these
names; with a tension equaliser the imbalance is that of the equalised hoist.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from . import metrics
from .compilation import jit_quick
from .deviation import DriveDeviation
from .driver import check_inputs, n_records, run_checked, simulated_time, split_needed
from .motion import TrapezoidalProfile
from .params import HoistParams
from .roots import eager_slopes, largest_feasible, program_slopes, slope_program
from .solver import SolverConfig
from .superposition import DESIGN_CONFIG, check_basis, drum_imbalance, superposable


class XiTolerance(NamedTuple):
    """Result of `max_tolerable_xi`.

    xi: largest radius-error coefficient of rope 2 [-] (None when even xi = 0 violates the
    limit); feasible: whether the limit can be met; imbalance_at_zero [-]; iterations;
    history: list of (xi, smooth imbalance) evaluated; message: a sentence for people.
    """

    xi: float | None
    feasible: bool
    imbalance_at_zero: float
    iterations: int
    history: list
    message: str


def radius_error_deviation(xi, kappa_s, k: int) -> DriveDeviation:
    """The paper's drum deviation with radius error ``xi`` on the radius-error rope, round drums
    of out-of-roundness ``kappa_s`` with lobes n_i = i and alpha = 0.

    Every field has the per-rope shape ``(k,)`` (as `DriveDeviation.paper`), so that
    ``jax.vmap`` over ``xi`` gives ``(B, k)`` batches that `jaxhoist.sweep` reads as batched.
    """
    return DriveDeviation.paper(xi=xi, kappa_s=kappa_s, n_ropes=k)


def descent_config(params, profile, kappa_s, config: SolverConfig) -> tuple[SolverConfig, bool]:
    """``(config, split)`` of the descents of a search, with the inputs checked as `simulate`
    checks them (`jaxhoist.driver.check_inputs`), while the profile is concrete: inside the
    search's program it is an input (traced), where the checks cannot run, the run's length
    is not known (here: ``t_end`` set) and a split branch would be compiled in whether or not
    a jump of a(t) falls inside a step (``split``, `jaxhoist.driver.split_needed`)."""
    fixed = config.replace(t_end=simulated_time(profile, config))
    check_inputs(params, profile, radius_error_deviation(0.0, kappa_s, params.n_ropes), fixed)
    return fixed, split_needed(profile, fixed)


def descent(xi, params, profile, kappa_s, config: SolverConfig, split: bool):
    """The `jaxhoist.Result` of one descent with radius error ``xi`` [-] on rope 2 and drums of
    out-of-roundness ``kappa_s`` [-], inside a search's program (``config`` and ``split`` from
    `descent_config`): `simulate`'s run (`jaxhoist.driver.run_checked`)."""
    return run_checked(params, profile, radius_error_deviation(xi, kappa_s, params.n_ropes), config, split)


def smooth_imbalance(xi, params, profile, kappa_s, config: SolverConfig, settle: float, split: bool):
    """The smooth peak imbalance [-] of a `descent`, over the samples from ``settle`` [s] on."""
    return metrics.tension_imbalance(descent(xi, params, profile, kappa_s, config, split), smooth=True, settle=settle)


#: Value and xi-slope of `smooth_imbalance`: one program per configuration, settle time and
#: split (static arguments, by keyword).
imbalance_slope = slope_program(smooth_imbalance, static_argnames=("config", "settle", "split"))


def max_tolerable_xi(
    limit: float = 0.10,
    kappa_s: float = 0.0,
    params: HoistParams | None = None,
    profile=None,
    config: SolverConfig = DESIGN_CONFIG,
    settle: float = metrics.SETTLE,
    xi_max: float = 0.01,
    rtol: float = 1e-4,
    max_iter: int = 30,
    basis=None,
) -> XiTolerance:
    """Largest xi (rope 2) whose peak tension imbalance stays within ``limit`` [-].

    Safeguarded Newton on f(xi) = smooth imbalance(xi) - limit (`jaxhoist.roots.largest_feasible`):
    Newton steps from exact derivatives (``jax.jvp`` through the simulation), kept inside a
    bracket [lo, hi] with f(lo) <= 0 < f(hi) and replaced by bisection when they leave it.
    Stops when the bracket or the step is below ``rtol`` relative, or |f| < rtol * limit.
    With an equaliser (``params.equaliser``) the imbalance is that of the equalised hoist.

    ``basis``: the `basis_responses` of the same hoist, profile and ``config`` with slack "off"
    (no equaliser): each evaluation is then an exact superposition (the model is linear in the
    deviation) instead of a descent, with the same result to round-off and no compilation of
    the simulation's forward-mode program (``jaxhoist tolerance`` shares its allocation's basis).
    """
    if not (isinstance(limit, (int, float)) and 0 < limit < 1):
        raise ValueError(f"limit = {limit!r} must be a fraction in (0, 1), e.g. 0.10 for 10 %")
    params = HoistParams.paper() if params is None else params
    profile = TrapezoidalProfile() if profile is None else profile
    k = params.n_ropes

    fixed, split = descent_config(params, profile, kappa_s, config)
    last = n_records(profile, fixed) * fixed.record_every * fixed.dt  # the last sample [s]
    if not settle <= last:  # inside the compiled search the metric cannot check its window
        raise ValueError(f"settle = {settle:g} s leaves no samples: the run ends at t = {last:g} s")
    if basis is None:
        statics = {"config": fixed, "settle": float(settle), "split": split}
        value_and_slope = program_slopes(imbalance_slope, limit, params, profile, jnp.float64(kappa_s), **statics)
    else:
        if not superposable(params, config):
            raise ValueError(
                "max_tolerable_xi(basis=...) superposes tight, linear responses: it needs "
                f'config.slack = "off" (got {config.slack!r}) and no equaliser (its stops are not linear)'
            )
        check_basis(basis, k)

        @jit_quick
        def f(xi):
            dev = radius_error_deviation(xi, kappa_s, k)
            return drum_imbalance(basis, dev.xi[None], dev.kappa_s[None], dev.alpha[None], settle)[0] - limit

        value_and_slope = eager_slopes(f)
    root = largest_feasible(value_and_slope, xi_max, rtol, max_iter, limit)
    history = [(x, v + limit) for x, v in root.history]
    at_zero = root.f0 + limit
    if root.status == "infeasible":
        return XiTolerance(
            None,
            False,
            at_zero,
            1,
            history,
            f"even xi = 0 gives a peak imbalance of {100 * at_zero:.1f} % > {100 * limit:.1f} %: "
            "the out-of-roundness alone violates the limit; allocate tolerances jointly "
            "(jaxhoist.design.allocate_tolerances)",
        )
    if root.status == "x_max":
        return XiTolerance(
            xi_max,
            True,
            at_zero,
            root.iterations,
            history,
            f"the imbalance stays below {100 * limit:.1f} % up to xi_max = {xi_max:g}",
        )
    xi = root.x
    return XiTolerance(
        xi,
        True,
        at_zero,
        root.iterations,
        history,
        f"xi <= {xi:.4g} keeps the peak imbalance within {100 * limit:.1f} % "
        f"(radius error of {1e3 * xi * float(params.R):.2f} mm on R = {float(params.R):g} m)",
    )
