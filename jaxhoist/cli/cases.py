"""A run's case (parameters, profile, deviation, solver) from command-line options."""

from __future__ import annotations

from .. import casefile
from ..deviation import radius_error_vector
from .parser import record_every


def case_from_args(args) -> dict:
    """Paper defaults, then ``--from``, then ``--config``, then the explicit options (highest).

    Returns:
        The complete nested case dictionary (see :mod:`jaxhoist.casefile`).
    """
    case = casefile.paper_case()
    case["solver"]["record_every"] = 10
    if args.from_run:
        case = casefile.merge(case, casefile.from_npz(args.from_run))
    if args.config:
        case = casefile.merge(case, casefile.load(args.config))
    over: dict[str, dict] = {"profile": {}, "deviation": {}, "solver": {}}
    for opt in ("l0", "l_max", "v_max", "a_max"):
        if getattr(args, opt) is not None:
            over["profile"][opt] = getattr(args, opt)
    if args.kappa_s is not None:
        over["deviation"]["kappa_s"] = args.kappa_s
    if args.xi is not None:
        k = case["params"].get("n_ropes", 2)
        over["deviation"]["xi"] = [float(x) for x in radius_error_vector(args.xi, k)]
    for opt in ("n_elements", "dt", "t_end", "slack", "formulation", "integrator", "rho_inf", "record"):
        if getattr(args, opt) is not None:
            over["solver"][opt] = getattr(args, opt)
    if any(over["profile"]) and case["profile"].get("kind") != "trapezoidal":
        raise ValueError("--l0/--l-max/--v-max/--a-max apply to a trapezoidal profile only")
    if args.rho_inf is not None and {**case["solver"], **over["solver"]}.get("integrator") != "generalized_alpha":
        raise ValueError("--rho-inf applies to --integrator generalized_alpha only")
    case = casefile.merge(case, over)
    dt = case["solver"].get("dt", 1e-3)
    if not (isinstance(dt, (int, float)) and dt > 0):
        raise ValueError(f"solver.dt = {dt!r} must be > 0 [s]")
    if args.record_dt is not None:
        case["solver"]["record_every"] = record_every(args.record_dt, dt)
    return case
