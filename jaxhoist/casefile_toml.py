"""Case files as commented TOML: units and notes in the comments, the other profiles as examples.

`to_toml` renders a case dictionary (see `jaxhoist.casefile`): one table per part of
the case, a nested ``[profile.base]`` table for an emergency stop's planned motion, and, on
request, the other kinds of profile as commented-out tables that are valid TOML when
uncommented in place of ``[profile]``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

_UNITS = {
    "rho": "kg/m",
    "J": "kg m^2/m",
    "Qa": "N",
    "Qb": "N m",
    "Qc": "N m",
    "Qd": "N m^2",
    "zeta_u": "s",
    "zeta_th": "s",
    "m_c": "kg",
    "J_cx": "kg m^2",
    "J_cz": "kg m^2",
    "k_c": "N/m",
    "c_c": "N s/m",
    "r1": "m",
    "r2": "m",
    "d": "m",
    "R": "m",
    "g": "m/s^2",
    "l0": "m",
    "l_max": "m",
    "v_max": "m/s",
    "a_max": "m/s^2",
    "j_max": "m/s^3",
    "t_trip": "s",
    "deceleration": "m/s^2",
    "delay": "s",
    "t": "s",
    "l": "m",
    "length": "m",
    "duration": "s",
    "kappa_s": "-",
    "lobes": "-",
    "alpha": "rad",
    "xi": "-",
    "dt": "s",
    "t_end": "s",
    "stroke": "m",
    "area": "m^2",
    "damping": "N s/m",
    "piston_mass": "kg",
    "circuit_stiffness": "N/m",
}
_NOTES = {
    "direction": '"lower" (l0 -> l_max) or "hoist" (l_max -> l0)',
    "j_max": "jerk limit",
    "csv": "header t,l (or t,v and l0 [m]); relative to this file",
    "t_trip": "trip detected",
    "deceleration": "braking, against the travel",
    "delay": "brake dead time: it acts at t_trip + delay",
    "stroke": "half-stroke: the end stops at y = +-stroke",
    "damping": "on each piston's velocity",
    "circuit_stiffness": "oil stiffness; omitted = incompressible",
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def _table_lines(name: str, body: Mapping) -> list[str]:
    """``[name]`` and its keys (units and notes in comments), then its sub-tables."""
    lines = [f"[{name}]"]
    for key, value in body.items():
        if isinstance(value, Mapping):
            continue
        note = " ".join(x for x in (f"[{_UNITS[key]}]" if key in _UNITS else "", _NOTES.get(key, "")) if x)
        lines.append(f"{key} = {_toml_value(value)}" + (f"  # {note}" if note else ""))
    for key, value in body.items():
        if isinstance(value, Mapping):
            lines += _table_lines(f"{name}.{key}", value)
    return lines


#: Example profiles shown (commented out) by ``to_toml(..., alternatives=True)``.
EXAMPLE_PROFILES: dict[str, dict] = {
    "s-curve": {
        "kind": "s-curve",
        "l0": 30.0,
        "l_max": 1566.0,
        "v_max": 16.0,
        "a_max": 1.0,
        "j_max": 0.5,
        "direction": "lower",
    },
    "tabulated": {"kind": "tabulated", "t": [0.0, 2.0, 4.0, 6.0, 8.0, 10.0], "l": [30.0, 32.0, 38.0, 46.0, 54.0, 60.0]},
    "tabulated csv": {"kind": "tabulated", "csv": "trip.csv"},
    "emergency-stop": {
        "kind": "emergency-stop",
        "t_trip": 40.0,
        "deceleration": 5.0,
        "delay": 0.3,
        # The default TrapezoidalProfile().to_dict(), written out: importing the command line
        # runs no JAX operation, so that it can still choose the CPU device count (--cores).
        "base": {"kind": "trapezoidal", "l0": 30.0, "l_max": 1566.0, "v_max": 16.0, "a_max": 1.0, "direction": "lower"},
    },
    "constant": {"kind": "constant", "length": 500.0, "duration": 10.0},
}
ALTERNATIVE_MARK = "# --- alternative profile:"


def _alternatives() -> list[str]:
    lines = ["# Other profiles: replace the [profile] table above with one of these (remove the leading '# ')."]
    for label, body in EXAMPLE_PROFILES.items():
        lines.append(f"{ALTERNATIVE_MARK} {label} ---")
        lines += ["# " + line for line in _table_lines("profile", body)]
    return lines


def to_toml(case: Mapping, alternatives: bool = False) -> str:
    """A commented TOML rendering of ``case`` (units in the comments).

    Args:
        case: a (complete or partial) case dictionary.
        alternatives: after [profile], show the other kinds of profile as commented-out tables
            (each valid TOML when uncommented in place of [profile]).

    Returns:
        The TOML text.
    """
    head = {
        "params": "Ropes (one value per rope in lists), conveyance, guides and drum (Table 1)",
        "profile": 'kind = "trapezoidal", "s-curve", "tabulated", "emergency-stop" or "constant"',
        "deviation": "e_i = kappa_s R sin(lobes (l - l0) / R + alpha) + xi (l - l0), per rope (eq. 25)",
        "equaliser": "Tension equaliser (Equaliser, docs/equaliser.md): scalars or one value per rope; "
        "no table = rigid attachments",
        "solver": "Static solver choices (SolverConfig); t_end omitted = the whole profile",
    }
    lines = ["# jaxhoist case file (SI units). Edit and run: jaxhoist simulate --config case.toml --out run.npz", ""]
    for table in ("params", "profile", "deviation", "equaliser", "solver"):
        if table in case:
            lines += [f"# {head[table]}", *_table_lines(table, case[table])]
            if table == "profile" and alternatives:
                lines += _alternatives()
            lines.append("")
    return "\n".join(lines)
