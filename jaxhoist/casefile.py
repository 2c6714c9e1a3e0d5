"""Case files: every parameter of a run in TOML (read with the standard library's tomllib).

A case has four tables, [params], [profile], [deviation] and [solver], whose keys are the
fields of ``HoistParams``, ``TrapezoidalProfile`` / ``ConstantLength``, ``DriveDeviation``
and ``SolverConfig``. The same nested dictionary is stored as ``meta`` in every output, so a
run can be repeated from its own output (``jaxhoist simulate --from run.npz``).
"""
from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np

from .deviation import DriveDeviation
from .motion import ConstantLength, TrapezoidalProfile
from .params import ROPE_FIELDS, SCALAR_FIELDS, HoistParams
from .solver import SolverConfig

_PARAM_KEYS = ("n_ropes",) + ROPE_FIELDS + SCALAR_FIELDS
_PROFILE_KEYS = {"trapezoidal": ("l0", "l_max", "v_max", "a_max"), "constant": ("length", "duration")}
_DEV_KEYS = ("kappa_s", "lobes", "alpha", "xi")
_SOLVER_KEYS = tuple(f.name for f in dataclasses.fields(SolverConfig))
_UNITS = {
    "rho": "kg/m", "J": "kg m^2/m", "Qa": "N", "Qb": "N m", "Qc": "N m", "Qd": "N m^2", "zeta_u": "s",
    "zeta_th": "s", "m_c": "kg", "J_cx": "kg m^2", "J_cz": "kg m^2", "k_c": "N/m", "c_c": "N s/m", "r1": "m",
    "r2": "m", "d": "m", "R": "m", "g": "m/s^2", "l0": "m", "l_max": "m", "v_max": "m/s", "a_max": "m/s^2",
    "length": "m", "duration": "s", "kappa_s": "-", "lobes": "-", "alpha": "rad", "xi": "-", "dt": "s",
    "t_end": "s",
}


class CaseError(ValueError):
    """A case file or dictionary with an unknown key, a wrong type or a bad value."""


def paper_case(xi: float = 0.001) -> dict:
    """The paper's case (Table 1, trapezoidal profile, xi on rope 2) as a nested dictionary."""
    return {
        "params": HoistParams.paper().to_dict(),
        "profile": TrapezoidalProfile().to_dict(),
        "deviation": DriveDeviation.paper(xi=xi).to_dict(),
        "solver": {k: v for k, v in dataclasses.asdict(SolverConfig()).items() if v is not None},
    }


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def to_toml(case: dict) -> str:
    """A commented TOML rendering of ``case`` (units in the comments)."""
    head = {"params": "Ropes (one value per rope in lists), conveyance, guides and drum (Table 1)",
            "profile": 'kind = "trapezoidal" (l0, l_max, v_max, a_max) or "constant" (length, duration)',
            "deviation": "e_i = kappa_s R sin(lobes (l - l0) / R + alpha) + xi (l - l0), per rope (eq. 25)",
            "solver": "Static solver choices (SolverConfig); t_end omitted = the whole profile"}
    lines = ["# jaxhoist case file (SI units). Edit and run: jaxhoist simulate --config case.toml --out run.npz", ""]
    for table in ("params", "profile", "deviation", "solver"):
        lines += [f"# {head[table]}", f"[{table}]"]
        for key, value in case[table].items():
            unit = _UNITS.get(key)
            lines.append(f"{key} = {_toml_value(value)}" + (f"  # [{unit}]" if unit else ""))
        lines.append("")
    return "\n".join(lines)


def load(path) -> dict:
    """Read a case file; clear one-line errors for a missing file or invalid TOML."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"case file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: invalid TOML: {exc}") from None
    return check(data, source=str(path))


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check(case: dict, source: str = "case") -> dict:
    """Validate the keys and value types of a (possibly partial) case dictionary."""
    allowed = {"params": _PARAM_KEYS, "profile": ("kind",) + sum(_PROFILE_KEYS.values(), ()),
               "deviation": _DEV_KEYS, "solver": _SOLVER_KEYS}
    for table, body in case.items():
        if table not in allowed:
            raise CaseError(f"{source}: unknown table [{table}] (allowed: {', '.join(allowed)})")
        if not isinstance(body, dict):
            raise CaseError(f"{source}: {table} must be a table")
        for key, value in body.items():
            where = f"{source}: {table}.{key}"
            if key not in allowed[table]:
                raise CaseError(f"{where} is not a known key (allowed: {', '.join(allowed[table])})")
            if table == "solver":
                if isinstance(getattr(SolverConfig(), key), str):  # slack, initial, formulation, ...
                    ok = isinstance(value, str)
                elif key in ("n_elements", "record_every", "contact_iterations"):
                    ok = isinstance(value, int) and not isinstance(value, bool)
                else:
                    ok = _is_number(value)
            elif key == "kind":
                ok = value in _PROFILE_KEYS
            elif key == "n_ropes":
                ok = isinstance(value, int) and not isinstance(value, bool)
            else:
                ok = _is_number(value) or (isinstance(value, list) and all(_is_number(x) for x in value))
            if not ok:
                raise CaseError(f"{where} = {value!r} has the wrong type")
    return case


def merge(base: dict, override: dict) -> dict:
    """``base`` with the tables of ``override`` updated key by key (a new dictionary)."""
    out = {t: dict(v) for t, v in base.items()}
    for table, body in override.items():
        if table == "profile" and "kind" in body and body["kind"] != out.get("profile", {}).get("kind"):
            out["profile"] = {}
        out.setdefault(table, {}).update(body)
    return out


def build(case: dict):
    """(params, profile, deviation, solver) from a complete case dictionary."""
    check(case)
    try:
        p = dict(case["params"])
        params = HoistParams(n_ropes=p.pop("n_ropes", 2), **p)
        prof = dict(case["profile"])
        kind = prof.pop("kind", "trapezoidal")
        profile = (TrapezoidalProfile if kind == "trapezoidal" else ConstantLength)(**prof)
        dev = DriveDeviation(**{k: np.asarray(v, dtype=float) for k, v in case["deviation"].items()})
        solver = SolverConfig(**case["solver"])
    except TypeError as exc:  # a missing required field
        raise CaseError(f"incomplete case: {exc}") from None
    return params, profile, dev, solver


def from_npz(path) -> dict:
    """The case stored in an output file's ``meta``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"output file {str(path)!r} does not exist")
    with np.load(path) as data:
        if "meta" not in data.files:
            raise CaseError(f"{path} has no 'meta' entry: it was not written by jaxhoist")
        meta = json.loads(str(data["meta"]))
    if "case" not in meta:
        raise CaseError(f"{path} does not record its case (written by an older jaxhoist)")
    return check(meta["case"], source=str(path))
