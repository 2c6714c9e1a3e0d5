"""Case files: every parameter of a run in TOML (read with the standard library's tomllib).

A case has four tables, [params], [profile], [deviation] and [solver], whose keys are the
fields of ``HoistParams``, the motion profile, ``DriveDeviation`` and ``SolverConfig``.
``[profile]`` names its ``kind``:

- ``"trapezoidal"``: l0, l_max [m], v_max [m/s], a_max [m/s^2], direction ("lower" | "hoist");
- ``"s-curve"``: the same and j_max [m/s^3];
- ``"tabulated"``: lists t [s] and l [m], or ``csv = "file.csv"`` (header ``t,l``, or ``t,v``
  with ``l0`` [m]; a relative path is relative to the case file);
- ``"emergency-stop"``: t_trip [s], deceleration [m/s^2], delay [s] and the planned motion
  in a nested ``[profile.base]`` table (any kind);
- ``"constant"``: length [m], duration [s].

An optional ``[equaliser]`` table holds the fields of ``Equaliser`` (a tension equaliser,
``HoistParams.equaliser``, docs/equaliser.md): stroke [m], area [m^2], damping [N s/m],
piston_mass [kg] (scalars or one value per rope), circuit_stiffness [N/m]; without it the
attachments are rigid (the paper).

The same nested dictionary is stored as ``meta`` in every output (the profile as its
``to_dict()``: a CSV's samples are stored, not its path), so a run can be repeated from its
own output (``jaxhoist simulate --from run.npz``).
"""

from __future__ import annotations

import copy
import dataclasses
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path

from . import limits
from .casefile_toml import ALTERNATIVE_MARK, EXAMPLE_PROFILES, to_toml
from .deviation import DriveDeviation
from .equaliser import FIELDS as EQUALISER_FIELDS
from .equaliser import Equaliser
from .io import load_npz_meta
from .motion import DIRECTIONS, TrapezoidalProfile, profile_from_dict, profile_kinds
from .params import ROPE_FIELDS, SCALAR_FIELDS, HoistParams
from .profiles_tabulated import TabulatedProfile
from .solver import SolverConfig

__all__ = [
    "ALTERNATIVE_MARK",
    "EXAMPLE_PROFILES",
    "OPTIONAL_TABLES",
    "PROFILE_KEYS",
    "TABLES",
    "CaseError",
    "build",
    "build_profile",
    "check",
    "from_npz",
    "load",
    "merge",
    "paper_case",
    "to_toml",
]

TABLES = ("params", "profile", "deviation", "solver")
#: Tables a case may have: ``[equaliser]`` (absent: rigid attachments).
OPTIONAL_TABLES = ("equaliser",)
#: Deepest nesting of ``[profile.base]`` tables (an emergency stop of an emergency stop ...).
MAX_PROFILE_DEPTH = 4
PROFILE_KEYS = {
    kind: tuple(f.name for f in dataclasses.fields(cls) if f.init) + (("csv", "l0") if kind == "tabulated" else ())
    for kind, cls in profile_kinds().items()
}
_PARAM_KEYS = ("n_ropes", *ROPE_FIELDS, *SCALAR_FIELDS)
_DEV_KEYS = ("kappa_s", "lobes", "alpha", "xi")
_SOLVER_KEYS = tuple(f.name for f in dataclasses.fields(SolverConfig))
_SOLVER_INTS = {
    "n_elements": limits.MAX_ELEMENTS,
    "record_every": limits.MAX_STEPS,
    "contact_iterations": limits.MAX_CONTACT_ITERATIONS,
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


def _read_text(path: Path, what: str) -> str:
    """The UTF-8 text of an input file; one-line errors naming the path."""
    text = os.fspath(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {text!r} does not exist") from None
    except OSError as e:
        raise type(e)(f"cannot read {what} {text!r}: {e.strerror or e}") from None
    if os.path.isdir(path):
        raise IsADirectoryError(f"{what} {text!r} is a directory")
    if st.st_size > limits.MAX_FILE_BYTES:
        raise limits.LimitError(
            f"{what} {text!r} has {st.st_size:,} bytes, more than the limit of "
            f"{limits.MAX_FILE_BYTES:,} (jaxhoist.limits)"
        )
    try:
        data = path.read_bytes()
    except OSError as e:
        raise type(e)(f"cannot read {what} {text!r}: {e.strerror or e}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise CaseError(f"{text}: not a UTF-8 text file (byte 0x{data[e.start]:02x} at offset {e.start})") from None


def _resolve_csv(profile: dict, directory: Path) -> None:
    """Make the ``csv`` paths of a profile (and its bases) relative to ``directory`` (in place)."""
    if isinstance(profile.get("csv"), str) and not os.path.isabs(profile["csv"]):
        profile["csv"] = os.path.join(os.fspath(directory), profile["csv"])
    if isinstance(profile.get("base"), dict):
        _resolve_csv(profile["base"], directory)


def load(path) -> dict:
    """Read and check a case file (a partial case: missing tables and keys keep their defaults).

    Args:
        path: the TOML file; a profile's relative ``csv`` path is taken relative to its folder.

    Returns:
        The case dictionary.

    Raises:
        FileNotFoundError, IsADirectoryError, PermissionError: naming the path.
        CaseError: not UTF-8, invalid TOML, an unknown key or a wrong type, naming the path and key.
        limits.LimitError: a file over ``limits.MAX_FILE_BYTES`` or a value over a limit.
    """
    path = Path(path)
    text = _read_text(path, "case file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise CaseError(f"{path}: invalid TOML: nested too deeply") from None
    check(data, source=str(path))
    if isinstance(data.get("profile"), dict):
        _resolve_csv(data["profile"], path.parent)
    return data


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number_or_list(v) -> bool:
    return _is_number(v) or (isinstance(v, list) and bool(v) and all(_is_number(x) for x in v))


def known_kind(kind) -> bool:
    """Whether ``kind`` names a profile kind (a list or a table is none: unhashable)."""
    return isinstance(kind, str) and kind in PROFILE_KEYS


def _check_profile(body, where: str, depth: int = 0) -> None:
    """Keys and types of a (possibly partial) profile table; nested ``base`` tables too."""
    if not isinstance(body, dict):
        raise CaseError(f"{where} must be a table, got {type(body).__name__}")
    kind = body.get("kind")
    known = known_kind(kind)
    if "kind" in body and not known:
        raise CaseError(f"{where}.kind = {kind!r} is unknown; it must be one of {', '.join(map(repr, PROFILE_KEYS))}")
    allowed = PROFILE_KEYS[kind] if known else tuple(dict.fromkeys(sum(PROFILE_KEYS.values(), ())))
    for key, value in body.items():
        if key == "kind":
            continue
        if key not in allowed:
            raise CaseError(f"{where}.{key} is not a known key for kind {kind!r} (allowed: kind, {', '.join(allowed)})")
        if key == "direction":
            if value not in DIRECTIONS:
                raise CaseError(f"{where}.direction = {value!r} must be one of {', '.join(map(repr, DIRECTIONS))}")
        elif key == "base":
            if depth + 1 > MAX_PROFILE_DEPTH:
                raise CaseError(f"{where}.base nests profiles deeper than {MAX_PROFILE_DEPTH} levels")
            _check_profile(value, f"{where}.base", depth + 1)
        elif key == "csv":
            if not (isinstance(value, str) and value):
                raise CaseError(f"{where}.csv = {value!r} must be a file name (a string)")
        elif not ((key in ("t", "l") and _number_or_list(value)) or (key not in ("t", "l") and _is_number(value))):
            raise CaseError(f"{where}.{key} = {value!r} has the wrong type")


def check(case, source: str = "case") -> dict:
    """Validate the keys and value types of a (possibly partial) case dictionary.

    Args:
        case: ``{table: {key: value}}``.
        source: the file named in error messages.

    Returns:
        ``case`` itself.

    Raises:
        CaseError: naming ``source`` and the table or key. limits.LimitError: a count over a limit.
    """
    if not isinstance(case, dict):
        raise CaseError(f"{source}: a case must be a table of tables ({', '.join(TABLES)}), got {type(case).__name__}")
    allowed = {"params": _PARAM_KEYS, "deviation": _DEV_KEYS, "solver": _SOLVER_KEYS, "equaliser": EQUALISER_FIELDS}
    for table, body in case.items():
        if table not in TABLES + OPTIONAL_TABLES:
            raise CaseError(f"{source}: unknown table [{table}] (allowed: {', '.join(TABLES + OPTIONAL_TABLES)})")
        if not isinstance(body, dict):
            raise CaseError(f"{source}: {table} must be a table, got {type(body).__name__}")
        if table == "profile":
            _check_profile(body, f"{source}: profile")
            continue
        for key, value in body.items():
            where = f"{source}: {table}.{key}"
            if key not in allowed[table]:
                raise CaseError(f"{where} is not a known key (allowed: {', '.join(allowed[table])})")
            integer = key in _SOLVER_INTS or key == "n_ropes"
            if table == "solver" and isinstance(getattr(SolverConfig(), key), str):  # slack, initial, ...
                ok = isinstance(value, str)
            elif integer:
                ok = isinstance(value, int) and not isinstance(value, bool)
            elif table == "solver":
                ok = _is_number(value)
            else:
                ok = _number_or_list(value)
            if not ok:
                raise CaseError(f"{where} = {value!r} has the wrong type")
            limit = limits.MAX_ROPES if key == "n_ropes" else _SOLVER_INTS.get(key)
            if integer and value > limit:
                raise limits.LimitError(f"{where} = {value} exceeds the limit of {limit:,} (jaxhoist.limits)")
    return case


def _merge_profile(base: dict, over: dict) -> dict:
    if "kind" in over and over["kind"] != base.get("kind"):
        return copy.deepcopy(over)
    out = copy.deepcopy(base)
    if "csv" in over:
        out = {k: v for k, v in out.items() if k not in ("t", "l", "l0")}
    if "t" in over or "l" in over:
        out = {k: v for k, v in out.items() if k not in ("csv", "l0")}
    for key, value in over.items():
        if key == "base" and isinstance(value, dict) and isinstance(out.get("base"), dict):
            out["base"] = _merge_profile(out["base"], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def merge(base: Mapping, override: Mapping) -> dict:
    """``base`` with the tables of ``override`` updated key by key (a new dictionary).

    A profile of another ``kind`` replaces the profile; one of the same kind (or without a
    kind) updates it key by key, nested ``[profile.base]`` tables likewise; a tabulated
    profile's ``csv`` replaces its ``t`` and ``l`` and vice versa.
    """
    out = {t: copy.deepcopy(dict(v)) for t, v in base.items()}
    for table, body in override.items():
        if table == "profile":
            out["profile"] = _merge_profile(out.get("profile", {}), dict(body))
        else:
            out.setdefault(table, {}).update(copy.deepcopy(dict(body)))
    return out


def build_profile(d: Mapping, where: str = "profile"):
    """The motion profile of a checked ``[profile]`` table (reading a tabulated profile's ``csv``).

    Raises:
        CaseError: a missing key or a bad value, naming ``where`` and the key (and the CSV file).
    """
    body = dict(d)
    kind = body.get("kind")
    if not known_kind(kind):
        raise CaseError(f"{where}.kind = {kind!r} must be one of {', '.join(map(repr, PROFILE_KEYS))}")
    try:
        if kind == "tabulated" and "csv" in body:
            if "t" in body or "l" in body:
                raise ValueError("give either csv or the lists t and l, not both")
            csv = Path(body["csv"])
            _read_text(csv, "profile CSV file")  # exists, size, UTF-8: one-line errors naming the file
            return TabulatedProfile.from_csv(csv, l0=body.get("l0"))
        if kind == "tabulated" and "l0" in body:
            raise ValueError("l0 applies to a csv file of t,v samples only; the lists t and l give the lengths")
        if isinstance(body.get("base"), Mapping):
            body["base"] = build_profile(body["base"], f"{where}.base")
        return profile_from_dict(body)
    except CaseError:
        raise
    except (ValueError, TypeError) as exc:
        raise CaseError(f"{where}: {exc}") from None


def build(case: Mapping, check_limits: bool = True, labels: Mapping[str, str] | None = None):
    """(params, profile, deviation, solver) from a complete case dictionary (an ``[equaliser]``
    table, when present and not empty, becomes ``params.equaliser``).

    Args:
        case: the case (see the module docstring).
        check_limits: also check the run against `jaxhoist.limits.check_run`.
        labels: field -> command-line option, to name options in limit errors.

    Returns:
        ``(HoistParams, profile, DriveDeviation, SolverConfig)``.

    Raises:
        CaseError: a missing or bad value naming its table and key. ValueError, TypeError: from the
            constructors, naming the field. limits.LimitError: over a limit.
    """
    check(case)
    missing = [t for t in TABLES if t not in case]
    if missing:
        raise CaseError(f"incomplete case: no [{'], ['.join(missing)}] table")
    try:
        p = dict(case["params"])
        if case.get("equaliser"):
            p["equaliser"] = Equaliser(**case["equaliser"])
        params = HoistParams(n_ropes=p.pop("n_ropes", 2), **p)
        dev = DriveDeviation(**case["deviation"])
        solver = SolverConfig(**case["solver"])
    except TypeError as exc:  # a missing required field
        raise CaseError(f"incomplete case: {exc}") from None
    profile = build_profile(case["profile"])
    if check_limits:
        limits.check_run(params, profile, solver, labels=labels)
    return params, profile, dev, solver


def from_npz(path) -> dict:
    """The case stored in an output file's ``meta``.

    Raises:
        FileNotFoundError, IsADirectoryError, PermissionError, jaxhoist.io.CorruptOutputError: naming the path.
        CaseError: no case recorded, or not a table of tables.
    """
    meta = load_npz_meta(path)
    if "case" not in meta:
        raise CaseError(f"{os.fspath(path)!r} does not record its case (not written by jaxhoist simulate)")
    return check(meta["case"], source=os.fspath(path))
