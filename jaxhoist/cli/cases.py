"""A run's case (parameters, profile, deviation, solver) from command-line options."""

from __future__ import annotations

import argparse
import copy
import math

from .. import casefile, limits
from ..deviation import radius_error_vector
from .parser import LABELS, UsageError, record_every

#: Options that set the travel of a trapezoidal or s-curve profile, with their fields.
TRAVEL = {"--l0": "l0", "--l-max": "l_max", "--v-max": "v_max", "--a-max": "a_max", "--direction": "direction"}
#: Options that wrap the profile in an emergency stop, with the fields they set.
BRAKE = {"--trip-time": "t_trip", "--brake-deceleration": "deceleration", "--brake-delay": "delay"}
POINT_TO_POINT = ("trapezoidal", "s-curve")


def _given(args: argparse.Namespace, option: str):
    return getattr(args, option[2:].replace("-", "_"), None)


def profile_options_given(args: argparse.Namespace) -> list[str]:
    """The profile options given on the command line."""
    names = [*TRAVEL, "--j-max", "--profile-csv", *BRAKE]
    return [o for o in names if _given(args, o) is not None]


def profile_from_args(profile: dict, args: argparse.Namespace) -> dict:
    """``profile`` (a case's ``[profile]`` table) changed by the profile options.

    ``--profile-csv`` replaces the travel by a tabulated profile (``--l0``: its length at t = 0
    for a t,v file); ``--j-max`` switches a trapezoidal profile to an s-curve with the same
    travel; ``--l0/--l-max/--v-max/--a-max/--direction`` set the travel of a trapezoidal or
    s-curve profile; ``--trip-time``, ``--brake-deceleration`` and ``--brake-delay`` wrap the
    result in an emergency stop (or change the case's emergency stop, whose base the other
    options then act on).

    Args:
        profile: the case's ``[profile]`` table (not changed).
        args: the parsed options.

    Returns:
        The new ``[profile]`` table (checked and built later by `jaxhoist.casefile.build`).

    Raises:
        UsageError: an option that does not apply to the profile, naming it and the profile's kind.
    """
    base = copy.deepcopy(profile)
    stop = None
    travel = {o: f for o, f in TRAVEL.items() if _given(args, o) is not None}
    brake = {f: _given(args, o) for o, f in BRAKE.items() if _given(args, o) is not None}
    if base.get("kind") == "emergency-stop":
        if not isinstance(base.get("base"), dict):  # an incomplete case: casefile.build names the missing key
            if travel or _given(args, "--j-max") is not None or _given(args, "--profile-csv") is not None:
                raise UsageError("the case's emergency stop has no [profile.base] table for the profile options")
            return {**base, **brake}
        stop = {k: v for k, v in base.items() if k != "base"}
        base = base["base"]
    kind = base.get("kind", "trapezoidal")
    csv = _given(args, "--profile-csv")
    if csv is not None:
        wrong = [o for o in (*travel, "--j-max") if o != "--l0" and _given(args, o) is not None]
        if wrong:
            raise UsageError(
                f"{', '.join(wrong)} {'does' if len(wrong) == 1 else 'do'} not apply to --profile-csv "
                "(a tabulated profile: the file gives the motion)"
            )
        base = {"kind": "tabulated", "csv": csv}
        if _given(args, "--l0") is not None:
            base["l0"] = args.l0
    else:
        if _given(args, "--j-max") is not None:
            if kind not in POINT_TO_POINT:
                raise UsageError(
                    f"--j-max switches a trapezoidal profile to an s-curve; it does not apply to the "
                    f"case's {kind!r} profile"
                )
            keep = ("l0", "l_max", "v_max", "a_max", "direction")
            base = {"kind": "s-curve", **{k: base[k] for k in keep if k in base}, "j_max": args.j_max}
            kind = "s-curve"
        if travel and kind == "tabulated" and "csv" in base and list(travel) == ["--l0"]:
            base["l0"] = args.l0
        elif travel:
            if kind not in POINT_TO_POINT:
                raise UsageError(
                    f"{', '.join(travel)} apply to a trapezoidal or s-curve profile, not to the case's {kind!r} profile"
                )
            base.update({f: _given(args, o) for o, f in travel.items()})
    if brake and stop is None:
        missing = [o for o in ("--trip-time", "--brake-deceleration") if _given(args, o) is None]
        if missing:
            raise UsageError(
                f"{' and '.join(missing)} needed too: an emergency stop needs a trip time and a braking "
                f"deceleration (given: {', '.join(o for o in BRAKE if _given(args, o) is not None)})"
            )
        stop = {"kind": "emergency-stop"}
    if stop is None:
        return base
    return {**stop, **brake, "base": base}


def base_case(args: argparse.Namespace) -> dict:
    """Paper defaults, then ``--from``, then ``--config``, then the profile and equaliser options.

    Args:
        args: the parsed options (``from_run``, ``config`` and the profile options where the command has them).

    Returns:
        The nested case dictionary (see `jaxhoist.casefile`), not yet checked against the limits.
    """
    case = casefile.paper_case()
    case["solver"]["record_every"] = 10
    if getattr(args, "from_run", None):
        case = casefile.merge(case, casefile.from_npz(args.from_run))
    if getattr(args, "config", None):
        case = casefile.merge(case, casefile.load(args.config))
    case["profile"] = profile_from_args(case["profile"], args)
    eq = equaliser_options(args)
    if eq:
        if "stroke" not in eq and "stroke" not in case.get("equaliser", {}):
            raise UsageError(
                "--equaliser-damping and --equaliser-area need --equaliser-stroke (or an [equaliser] table)"
            )
        case = casefile.merge(case, {"equaliser": eq})
    return case


def equaliser_options(args: argparse.Namespace) -> dict:
    """The ``[equaliser]`` keys given by the ``--equaliser-*`` options (empty: none given)."""
    eq = {}
    for key in ("stroke", "damping", "area"):
        value = getattr(args, f"equaliser_{key}", None)
        if value is not None:
            eq[key] = value
    return eq


def check_dt(dt: float) -> None:
    """Refuse a non-positive or non-finite time step (``--dt``)."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"--dt = {dt!r} s must be a finite number > 0")


def case_from_args(args: argparse.Namespace) -> dict:
    """``simulate``: `base_case`, then the explicit options (highest).

    Args:
        args: the parsed ``simulate`` options.

    Returns:
        The complete nested case dictionary (see `jaxhoist.casefile`).
    """
    case = base_case(args)
    over: dict[str, dict] = {"deviation": {}, "solver": {}}
    if args.kappa_s is not None:
        over["deviation"]["kappa_s"] = args.kappa_s
    if args.xi is not None:
        k = case["params"].get("n_ropes", 2)
        limits.check_count("params.n_ropes", k, limits.MAX_ROPES, "ropes")
        over["deviation"]["xi"] = [float(x) for x in radius_error_vector(args.xi, k)]
    for opt in ("n_elements", "dt", "t_end", "slack", "formulation", "integrator", "rho_inf", "record"):
        if getattr(args, opt) is not None:
            over["solver"][opt] = getattr(args, opt)
    if args.rho_inf is not None and {**case["solver"], **over["solver"]}.get("integrator") != "generalized_alpha":
        raise ValueError("--rho-inf applies to --integrator generalized_alpha only")
    case = casefile.merge(case, over)
    check_solver_options(case, args)
    dt = case["solver"].get("dt", 1e-3)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"solver.dt (--dt) = {dt!r} must be a finite number > 0 [s]")
    if args.record_dt is not None:
        case["solver"]["record_every"] = record_every(args.record_dt, dt)
    return case


def check_solver_options(case: dict, args: argparse.Namespace) -> None:
    """Limits of the model size set by options (``--n-elements``), named by option before the case is built."""
    n = getattr(args, "n_elements", None)
    if n is not None:
        limits.check_model(case["params"].get("n_ropes", 2), n, LABELS)


def build(case: dict) -> tuple:
    """`jaxhoist.casefile.build` with the limits' messages naming the command-line options.

    Args:
        case: the complete case.

    Returns:
        ``(params, profile, deviation, solver)``.
    """
    return casefile.build(case, labels=LABELS)
