"""``jaxhoist report``: a hoist engineer's one-page report of a case (or two side by side)."""

from __future__ import annotations

import argparse
import functools

import numpy as np

from .. import casefile
from ..io import load_npz_meta, make_output_dir, prepare_output_dir, save_text
from .cases import base_case, build
from .parser import RESULT_KEYS, UsageError, add_cache_option, add_case_options, add_profile_options


def add_report_parser(sub) -> argparse.ArgumentParser:
    """Register the ``report`` subcommand on ``sub`` (an argparse subparsers object)."""
    r = sub.add_parser("report", help="a one-page HTML report with metrics, rule checks, summary.json and CSV")
    add_case_options(r, from_run=True)
    add_profile_options(r)
    r.add_argument(
        "--compare",
        default=None,
        metavar="CASE.toml",
        help="a second case file, simulated and shown side by side (e.g. with and without an equaliser)",
    )
    r.add_argument(
        "--settle",
        type=float,
        default=5.0,
        help="settling time [s] excluded from the metrics (default 5; the start-up transient)",
    )
    r.add_argument(
        "--breaking-force",
        type=float,
        default=None,
        help="rope breaking force [N] for the safety factor (default: the case's params.breaking_force)",
    )
    r.add_argument("--out", required=True, help="output directory (index.html, summary.json, timeseries.csv)")
    r.add_argument("--overwrite", action="store_true", help="replace existing files in the output directory")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    add_cache_option(r)
    return r


def result_from_npz(path):
    """The `jaxhoist.Result` stored by ``jaxhoist simulate`` in ``path``.

    Fields an older output does not store are rebuilt: ``mask`` from ``slack``, ``valid``
    (the file was written, so the run was valid) and ``constraint_residual`` (zeros).
    """
    import jaxhoist as jh

    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in RESULT_KEYS if k not in data.files]
        if missing:
            raise ValueError(f"{path}: not a 'jaxhoist simulate' output (no {', '.join(missing)})")
        arrays = {k: np.asarray(data[k]) for k in data.files if k in jh.Result._fields}
    steps = arrays["t"].shape[0]
    arrays.setdefault("mask", 1.0 - arrays["slack"].astype(float))
    arrays.setdefault("valid", np.ones(steps, bool))
    arrays.setdefault("constraint_residual", np.zeros(steps))
    fields: dict = {k: arrays[k] for k in jh.Result._fields if k in arrays}
    return jh.Result(**fields)


def simulated(case: dict, quiet: bool):
    """Build and simulate a case: ``(params, profile, deviation, result)``."""
    import jaxhoist as jh

    params, profile, dev, cfg = build(case)
    return params, profile, dev, jh.simulate(params, profile, dev, cfg, progress=not quiet)


def cmd_report(args) -> None:
    """``jaxhoist report``: metrics, rule checks and figures of a case (default: the paper's xi = 0.001)."""
    from .. import report as rp
    from .. import rules

    if not (np.isfinite(args.settle) and args.settle >= 0):
        raise ValueError(f"--settle = {args.settle:g} s must be a finite number >= 0")
    if args.breaking_force is not None and not (np.isfinite(args.breaking_force) and args.breaking_force > 0):
        raise ValueError(f"--breaking-force = {args.breaking_force:g} N must be a finite number > 0")
    out = prepare_output_dir(args.out, rp.report_files(compare=bool(args.compare)), args.overwrite)
    case = base_case(args)
    other = None
    if args.compare:
        other = casefile.merge(casefile.paper_case(), casefile.load(args.compare))
    for c in (case, other):
        if c is not None:
            end = c["solver"].get("t_end")
            if end is not None and end <= args.settle:
                raise UsageError(f"t_end = {end:g} s must exceed --settle = {args.settle:g} s")
    if args.from_run:
        load_npz_meta(args.from_run)  # one-line errors for a broken file
        params, profile, dev, _ = build(case)
        res = result_from_npz(args.from_run)
    else:
        params, profile, dev, res = simulated(case, args.quiet)
    compare = None
    if other is not None:
        p2, prof2, d2, r2 = simulated(other, args.quiet)
        compare = (args.compare, other, r2, p2, prof2, d2)
    checks = rules.rules_from_config(case.get("rules", {})) if case.get("rules") else None
    name = args.config or args.from_run or "paper case (xi = 0.001)"
    rep = rp.build_report(
        case,
        res,
        params,
        profile,
        dev,
        compare=compare,
        breaking_force=args.breaking_force,
        rules=checks,
        name=str(name),
        settle=args.settle,
    )
    make_output_dir(out)
    rp.write_report(out, rep, writer=functools.partial(save_text, overwrite=args.overwrite))
    for c in rep.cases:
        failed = [r.name for r in c.rules if not r.passed]
        verdict = (
            f"{len(failed)} of {len(c.rules)} checks failed ({', '.join(failed)})" if failed else "all checks passed"
        )
        print(f"{c.name}: {verdict}")
    print(f"wrote {', '.join(rep.files)} to {out}/")
