"""Export a single run to CSV (one header row, units in the column names) and to xarray / netCDF.

CSV columns, for k ropes (``units=False`` drops the unit suffixes):

    t_s, length_m, tension_bottom_1_N .. tension_bottom_k_N, tension_top_i_N, torque_top_i_Nm,
    torque_bottom_i_Nm, u_c_m, theta_c_rad, phi_c_rad, u_c_acc_m_s2, theta_c_acc_rad_s2,
    phi_c_acc_rad_s2, slack_i (0/1), mask_i, deviation_i_m, constraint_residual (m or rad),
    valid (0/1) [, equaliser_stroke_i_m when the result has it]

Values are written with ``repr`` precision, so reading them back reproduces every float64 exactly.
Writers: the functions that write a file accept ``writer(path, content)`` (content ``str`` or
``bytes``), e.g. an atomic writer; by default the file is written with a plain ``open()``.
"""

from __future__ import annotations

import io
import json
import os
import re
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # annotations only
    from .result import Result

#: Per-rope fields (steps, k): name -> (CSV unit suffix, units attribute, description).
ROPE_FIELDS = {
    "tension_bottom": ("N", "N", "tension at the conveyance (x = l)"),
    "tension_top": ("N", "N", "tension at the drum (x = 0)"),
    "torque_top": ("Nm", "N m", "torque at the drum (x = 0)"),
    "torque_bottom": ("Nm", "N m", "torque at the conveyance (x = l)"),
    "slack": ("", "1", "rope slack (attachment inactive)"),
    "mask": ("", "1", "attachment weight in [0, 1]"),
    "deviation": ("m", "m", "upper-end displacement e_i from the drum errors"),
    "equaliser_stroke": ("m", "m", "equaliser stroke"),
}
#: Time-series fields (steps,): name -> (CSV unit suffix, units attribute, description).
SERIES_FIELDS = {
    "t": ("s", "s", "time"),
    "length": ("m", "m", "rope length l(t)"),
    "constraint_residual": ("", "m or rad", "largest constraint residual (m for position rows, rad for twist rows)"),
    "valid": ("", "1", "sample trustworthy (finite, tensions within the physical bound)"),
}
#: Conveyance degrees of freedom and the units of (displacement, acceleration).
DOFS = (("u_c", "m", "m/s^2"), ("theta_c", "rad", "rad/s^2"), ("phi_c", "rad", "rad/s^2"))
_BOOL = ("slack", "valid")
_ORDER = (
    "t",
    "length",
    "tension_bottom",
    "tension_top",
    "torque_top",
    "torque_bottom",
    "conveyance_disp",
    "conveyance_acc",
    "slack",
    "mask",
    "deviation",
    "constraint_residual",
    "valid",
    "equaliser_stroke",
)


def _suffix(unit: str) -> str:
    return unit.replace("/", "_").replace("^", "").replace(" ", "")


def _fields(res) -> dict:
    """The present fields of a single result as numpy arrays (None fields dropped), checked."""
    if not hasattr(res, "_fields"):
        raise TypeError(f"expected a jaxhoist Result, got {type(res).__name__}")
    t = np.asarray(res.t)
    if t.ndim != 1:
        raise ValueError(
            f"export takes a single run, but res.t has shape {t.shape}: index the batch first, "
            "e.g. jax.tree_util.tree_map(lambda x: x[0], res)"
        )
    out = {name: np.asarray(getattr(res, name)) for name in res._fields if getattr(res, name) is not None}
    rank = {name: i for i, name in enumerate(_ORDER)}
    return {name: out[name] for name in sorted(out, key=lambda n: rank.get(n, len(rank)))}


def _columns(name: str, arr: np.ndarray, units: bool) -> list[tuple[str, np.ndarray]]:
    """(column name, values) of one field."""

    def named(base, unit):
        return f"{base}_{_suffix(unit)}" if units and unit else base

    if name in ("conveyance_disp", "conveyance_acc"):
        acc = name == "conveyance_acc"
        return [
            (named(dof + ("_acc" if acc else ""), u_acc if acc else u), arr[:, j])
            for j, (dof, u, u_acc) in enumerate(DOFS)
        ]
    if arr.ndim == 1:
        return [(named(name, SERIES_FIELDS.get(name, ("",))[0]), arr)]
    if arr.ndim == 2:
        return [(named(f"{name}_{i + 1}", ROPE_FIELDS.get(name, ("",))[0]), arr[:, i]) for i in range(arr.shape[1])]
    raise ValueError(f"field {name!r} has shape {arr.shape}; only (steps,) and (steps, k) fields can be exported")


def _text(values: np.ndarray) -> list[str]:
    if values.dtype.kind == "b":
        return ["1" if v else "0" for v in values.tolist()]
    return [repr(float(v)) for v in values.tolist()]


def _write(path, content, writer):
    if writer is not None:
        writer(path, content)
    elif isinstance(content, bytes):
        Path(path).write_bytes(content)
    else:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            fh.write(content)
    return path


def csv_text(res: Result, *, units: bool = True) -> str:
    """The CSV text of a single run (see the module docstring for the columns)."""
    cols = [c for name, arr in _fields(res).items() for c in _columns(name, arr, units)]
    header = ",".join(name for name, _ in cols)
    body = zip(*(_text(values) for _, values in cols))
    return header + "\n" + "\n".join(",".join(row) for row in body) + "\n"


def to_csv(res: Result, path_or_buffer: Any, *, units: bool = True, writer: Any = None) -> Any:
    """Write a single run as CSV: one header row (units in the names, e.g. ``tension_bottom_1_N``).

    Args:
        res: a single (unbatched) ``Result``; bools are written as 0/1.
        path_or_buffer: a file path or an object with ``write(str)``.
        units: append unit suffixes to the column names.
        writer: ``writer(path, text)`` used instead of ``open()`` for paths (e.g. an atomic writer).

    Returns:
        ``path_or_buffer``.
    """
    text = csv_text(res, units=units)
    if hasattr(path_or_buffer, "write"):
        path_or_buffer.write(text)
        return path_or_buffer
    return _write(path_or_buffer, text, writer)


def _expected(k: int, units: bool, extra: tuple[str, ...]) -> dict:
    """Column name -> (field, index) for k ropes (index: rope or dof; None for series)."""
    out = {}
    for name in _ORDER:
        if name == "equaliser_stroke" and name not in extra:
            continue
        if name in ("conveyance_disp", "conveyance_acc"):
            cols = _columns(name, np.zeros((1, 3)), units)
        else:
            cols = _columns(name, np.zeros((1, k)) if name in ROPE_FIELDS else np.zeros(1), units)
        for j, (col, _) in enumerate(cols):
            out[col] = (name, None if name in SERIES_FIELDS else j)
    return out


def from_csv(path_or_buffer: Any, *, with_units: bool = False) -> Any:
    """Read a CSV written by `to_csv` back into arrays, keyed like the ``Result`` fields.

    ``Result(**from_csv(path))`` rebuilds the result. Bool fields come back as bool.
    ``with_units=True`` also returns ``{field: units}`` (from the header; "" when written without units).
    """
    if hasattr(path_or_buffer, "read"):
        text = path_or_buffer.read()
    else:
        with open(path_or_buffer, encoding="utf-8", newline="") as fh:
            text = fh.read()
    header, _, body = text.partition("\n")
    names = header.strip().split(",")
    k = sum(1 for n in names if re.fullmatch(r"tension_bottom_\d+(_N)?", n))
    units = bool(names) and names[0] == "t_s"
    extra = ("equaliser_stroke",) if any(n.startswith("equaliser_stroke_") for n in names) else ()
    expected = _expected(k, units, extra)
    missing = [n for n in expected if n not in names]
    if missing or len(set(names)) != len(names):
        raise ValueError(
            f"not a CSV written by jaxhoist.export.to_csv ({k} ropes): missing columns {missing}"
            if missing
            else "repeated column names"
        )
    data = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.float64, ndmin=2)
    if data.shape[1] != len(names):
        raise ValueError(f"{data.shape[1]} values per row but {len(names)} column names")
    out: dict = {}
    for j, col in enumerate(names):  # other columns (fields of newer versions): name_i per rope, else a series
        m = re.fullmatch(r"(.+)_(\d+)", col)
        field, idx = expected.get(col) or ((m[1], int(m[2])) if m else (col, None))
        if idx is None:
            out[field] = data[:, j]
        else:
            out.setdefault(field, {})[idx] = data[:, j]
    out = {f: (np.stack([v[i] for i in sorted(v)], axis=1) if isinstance(v, dict) else v) for f, v in out.items()}
    for f in _BOOL:
        out[f] = out[f] != 0
    if not with_units:
        return out
    return out, {f: (_units_attr(f) if units else "") for f in out}


def _units_attr(field: str) -> str:
    if field in ROPE_FIELDS:
        return ROPE_FIELDS[field][1]
    if field in SERIES_FIELDS:
        return SERIES_FIELDS[field][1]
    if field not in ("conveyance_disp", "conveyance_acc"):
        return ""
    j = 2 if field == "conveyance_acc" else 1
    return ", ".join(f"{d[j]} ({d[0]})" for d in DOFS)


def _xarray():
    try:
        import xarray
    except ImportError as exc:
        raise ImportError(
            "jaxhoist.export.to_xarray needs xarray: install the optional extra "
            "(pip install 'jaxhoist[xarray]') or pip install xarray netCDF4"
        ) from exc
    return xarray


def to_xarray(res: Result, case: dict | None = None) -> Any:
    """A single run as an ``xarray.Dataset`` with dims ("time", "rope", "conveyance_dof").

    Coordinates: time [s] (the ``t`` field), rope 1..k, conveyance_dof ("u_c", "theta_c", "phi_c")
    with ``dof_units`` ("m", "rad", "rad") along it (kept by ``.sel``). Every variable has a
    ``units`` attribute ("1" for dimensionless and bool ones) and a ``long_name``. ``case`` (a
    JSON-able dictionary, e.g. the run's case file) is stored as JSON in ``attrs["case"]``.
    """
    xr = _xarray()
    fields = _fields(res)
    k = fields["tension_bottom"].shape[1]
    coords = {
        "time": ("time", fields.pop("t"), {"units": "s", "long_name": "time"}),
        "rope": ("rope", np.arange(1, k + 1), {"units": "1", "long_name": "rope number"}),
        "conveyance_dof": (
            "conveyance_dof",
            [d[0] for d in DOFS],
            {"units": "1", "long_name": "conveyance degree of freedom"},
        ),
        "dof_units": ("conveyance_dof", [d[1] for d in DOFS], {"units": "1", "long_name": "units of the dof"}),
    }
    data: dict[str, tuple] = {}
    for name, arr in fields.items():
        if name in ("conveyance_disp", "conveyance_acc"):
            what = "acceleration" if name == "conveyance_acc" else "displacement (dynamic)"
            data[name] = (
                ("time", "conveyance_dof"),
                arr,
                {"units": _units_attr(name), "long_name": f"conveyance {what}"},
            )
        elif arr.ndim == 2:
            unit, desc = ROPE_FIELDS.get(name, ("", "1", name))[1:]
            data[name] = (("time", "rope"), arr, {"units": unit, "long_name": desc})
        else:
            unit, desc = SERIES_FIELDS.get(name, ("", "1", name))[1:]
            data[name] = (("time",), arr, {"units": unit, "long_name": desc})
    attrs = {"source": "jaxhoist", "case": json.dumps(case if case is not None else {}, sort_keys=True)}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def to_netcdf(
    res: Result, path: Any, case: dict | None = None, *, writer: Any = None, engine: str | None = None
) -> Any:
    """Write `to_xarray` of a single run to a netCDF file.

    ``engine``: an xarray netCDF engine ("netcdf4", "scipy", ...; default: xarray's choice).
    ``writer(path, data: bytes)``: used instead of writing the file directly (the dataset is
    first written to a private temporary file, whose bytes are passed on).
    """
    ds = to_xarray(res, case)
    if writer is None:
        ds.to_netcdf(path, engine=engine)
        return path
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = os.path.join(tmp, "run.nc")
        ds.to_netcdf(tmp_path, engine=engine)
        data = Path(tmp_path).read_bytes()
    return _write(path, data, writer)
