"""A self-contained report of one run, or two side by side: ``index.html``, ``summary.json``, CSV.

`build_report` computes the metrics (`jaxhoist.metrics.summary`), the checks
(`jaxhoist.rules`) and the figures; `write_report` writes ``index.html`` (one page,
figures inline as PNG, no network resources, a print stylesheet), ``summary.json`` (strict JSON,
None/null for undefined values) and ``timeseries.csv`` (``timeseries_compare.csv`` for a second
case) into a directory.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # annotations only
    from .params import HoistParams
    from .result import Result

from . import export, metrics
from . import report_figures as figs
from . import rules as rules_mod
from .metrics import SETTLE, tolerance_units
from .report_html import render

__all__ = ["REPORT_FILES", "CaseReport", "Report", "build_report", "report_files", "tolerance_units", "write_report"]

#: The files `write_report` writes for one case (a second case adds ``timeseries_compare.csv``).
REPORT_FILES = ("index.html", "summary.json", "timeseries.csv")


def report_files(compare: bool = False) -> tuple[str, ...]:
    """The file names `write_report` writes, known before any work (to validate the outputs first)."""
    return REPORT_FILES + (("timeseries_compare.csv",) if compare else ())


@dataclasses.dataclass(frozen=True)
class CaseReport:
    """One run of a report: its inputs, metrics (`jaxhoist.metrics.summary`), checks and resonance."""

    name: str
    case: dict
    res: Any
    params: Any
    profile: Any
    deviation: Any
    metrics: dict
    rules: list
    resonance: Any
    settle: float

    def summary(self) -> dict:
        """``{"name", "case", "metrics", "rules"}`` as plain JSON-able Python."""
        return {
            "name": self.name,
            "case": _clean(self.case),
            "metrics": self.metrics,
            "rules": [r.to_dict() for r in self.rules],
        }


@dataclasses.dataclass(frozen=True)
class Report:
    """A built report: the case(s), the deviation limit of the figures, the PNG figures and the page.

    Attributes:
        cases: one or two `CaseReport` (the second from ``compare``).
        limit: the tension-deviation limit drawn in the figures [-].
        figures: name -> (caption, PNG bytes).
        html: the page (self-contained).
    """

    cases: tuple
    limit: float
    figures: dict
    html: str

    def summary(self) -> dict:
        """The content of ``summary.json``: the first case's name, case, metrics and rules, and
        the same under ``"compare"`` for a second case."""
        out = self.cases[0].summary()
        if len(self.cases) > 1:
            out["compare"] = self.cases[1].summary()
        return out

    def summary_json(self) -> str:
        """``summary.json`` text: strict JSON (no NaN or Infinity)."""
        return json.dumps(self.summary(), indent=2, allow_nan=False) + "\n"

    @property
    def files(self) -> tuple[str, ...]:
        """The file names `write_report` writes."""
        return report_files(len(self.cases) > 1)


def _clean(obj):
    """JSON-able copy: numpy to Python, NaN / inf to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    arr = np.asarray(obj)
    if arr.ndim:
        return [_clean(v) for v in arr.tolist()]
    if arr.dtype.kind in "iub":
        return arr.item()
    value = float(arr)
    return value if math.isfinite(value) else None


def _case_report(
    name, case, res, params, profile, deviation, *, breaking_force, rules, settle, emergency_stop, samples
) -> CaseReport:
    if np.ndim(res.t) != 1:
        raise ValueError(f"build_report takes single runs; {name!r} has res.t of shape {np.shape(res.t)}")
    t = np.asarray(res.t)
    resonance = None
    if deviation is not None:
        resonance = metrics.resonance_margin(params, profile, deviation, np.linspace(t[0], t[-1], samples))
    summary = metrics.summary(res, params, profile, deviation, breaking_force, settle=settle, resonance=resonance)
    checks = rules_mod.check_all(res, params, profile, rules, breaking_force, emergency_stop)
    if not case:
        case = {"params": params.to_dict(), "profile": profile.to_dict()}
        if deviation is not None:
            case["deviation"] = deviation.to_dict()
    return CaseReport(name, case, res, params, profile, deviation, summary, checks, resonance, settle)


def build_report(
    case: dict,
    res: Result,
    params: HoistParams,
    profile: Any,
    deviation: Any,
    *,
    compare: Any = None,
    breaking_force: Any = None,
    rules: Any = None,
    name: str = "case",
    settle: float = SETTLE,
    emergency_stop: bool | None = None,
    samples: int = 41,
    title: str | None = None,
) -> Report:
    """Compute the metrics, checks and figures of one run (and optionally a second) and render the page.

    Args:
        case: the run's case (the nested case-file dictionary; an empty one is rebuilt from the objects).
        res: its single (unbatched) ``Result``; params, profile, deviation: its inputs
            (``deviation`` None: no resonance margin, no frequency figure).
        compare: a second run ``(name, case, res, params, profile, deviation)``, shown side by side.
        breaking_force: the ropes' breaking force [N] (scalar or ``(k,)``) for the safety factor.
        rules: the checks (default `jaxhoist.rules.default_rules`).
        name: the first run's name; settle [s]: samples before it are excluded from the metrics
            (the rules keep their own settling times); emergency_stop: force the brake band on/off;
            samples: times along the run at which the natural frequencies are computed; title: page title.
    """
    if compare is not None and len(compare) != 6:
        raise ValueError("compare must be (name, case, res, params, profile, deviation)")
    rules = rules_mod.default_rules() if rules is None else tuple(rules)
    opts = dict(
        breaking_force=breaking_force, rules=rules, settle=settle, emergency_stop=emergency_stop, samples=samples
    )
    cases = [_case_report(name, case, res, params, profile, deviation, **opts)]
    if compare is not None:
        cases.append(_case_report(*compare, **opts))
    used = [r for r in rules if isinstance(r, rules_mod.TensionDeviationRule)]
    limit = used[0].limit if used else rules_mod.TensionDeviationRule().limit
    figures = {
        "tensions": (
            "Tension of each rope at the conveyance, with the mean of the ropes and the band of the "
            f"deviation limit (±{100 * limit:g} %); slack intervals shaded.",
            figs.tensions(cases, limit),
        ),
        "deviation": (
            "Deviation of each rope's tension from the mean of the ropes, with its limit "
            "(grey: settling time, excluded from the checks).",
            figs.deviation(cases, limit),
        ),
        "torques": ("Torque of each rope at the drum.", figs.torques(cases)),
        "acceleration": (
            "Absolute vertical acceleration of the conveyance (rope oscillation included) and the "
            "drum's acceleration a(t), downward positive; slack intervals shaded.",
            figs.acceleration(cases),
        ),
    }
    if all(c.resonance is not None for c in cases):
        figures["frequencies"] = (
            "Natural frequencies of the frozen system along the travel (grey) and the "
            "excitation frequencies n_i |v| / (2 π R) of the out-of-round drums (dashed); "
            "circle: the closest approach.",
            figs.frequencies(cases),
        )
    encoded = {key: (caption, base64.b64encode(png).decode("ascii")) for key, (caption, png) in figures.items()}
    title = title or f"Hoist simulation report: {' vs '.join(c.name for c in cases)}"
    page = render(cases, encoded, title, {r.name: r.description for r in rules})
    return Report(tuple(cases), limit, figures, page)


def write_report(out_dir: Any, report: Report, writer: Any = None) -> dict:
    """Write ``index.html``, ``summary.json`` and ``timeseries.csv`` (and ``timeseries_compare.csv``).

    Args:
        out_dir: the directory, created if missing.
        report: from `build_report`.
        writer: ``writer(path, text)`` used instead of ``open()`` (e.g. an atomic writer that refuses
            to overwrite); `Report.files` lists the names beforehand, for validation.

    Returns:
        file name -> path.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in report.files}

    def put(name, text):
        if writer is not None:
            writer(paths[name], text)
        else:
            paths[name].write_text(text, encoding="utf-8")

    put("index.html", report.html)
    put("summary.json", report.summary_json())
    for name, case in zip(("timeseries.csv", "timeseries_compare.csv"), report.cases):
        put(name, export.csv_text(case.res))
    return paths
