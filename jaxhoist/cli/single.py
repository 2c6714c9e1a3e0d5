"""Commands on one run: ``simulate``, ``frequencies`` and ``config``."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .. import casefile, limits
from ..io import check_outputs, save_npz
from ..modal import KINDS
from ..result import Result
from ..solver import SolverConfig
from .cases import base_case, build, case_from_args, profile_options_given
from .parser import LABELS, OPTIONAL_RESULT_KEYS, RESULT_KEYS, UsageError


def result_arrays(res: Result) -> dict:
    """The saved fields of a `jaxhoist.Result` as NumPy arrays (``equaliser_stroke`` only with an equaliser)."""
    keys = RESULT_KEYS + OPTIONAL_RESULT_KEYS
    return {k: np.asarray(getattr(res, k)) for k in keys if getattr(res, k) is not None}


def run_meta(case: dict) -> dict:
    """The ``meta`` stored in every output of a run: its case, version and units."""
    import jaxhoist as jh

    return {"case": case, "jaxhoist": jh.__version__, "units": "SI (m, s, N, N m, rad)"}


def cmd_simulate(args: argparse.Namespace) -> None:
    """``jaxhoist simulate``: one run to an .npz (or a timing report)."""
    import jaxhoist as jh

    if args.out is None and not args.timing:
        raise UsageError("the following arguments are required: --out")
    check_outputs({"--out": args.out}, args.overwrite)
    case = case_from_args(args)
    params, profile, dev, cfg = build(case)
    case["profile"] = profile.to_dict()  # what ran: a CSV's samples, not its path
    if args.timing:
        from ..result import raise_if_diverged
        from ..timing import time_step_and_run

        timing, res = time_step_and_run(params, profile, dev, cfg, repeats=200)
        print_timing(timing, cfg)
        if args.out is None:
            return
        raise_if_diverged(res)
    else:
        res = jh.simulate(params, profile, dev, cfg, progress=not args.quiet)
    arrays = result_arrays(res)
    save_result(args.out, res, arrays, run_meta(case), args.format, args.overwrite)
    T = arrays["tension_bottom"]
    print(
        f"wrote {args.out}: {T.shape[0]} samples, t = 0..{arrays['t'][-1]:.3f} s, "
        f"bottom tension {T.min() / 1e3:.1f}..{T.max() / 1e3:.1f} kN, slack fraction "
        + ", ".join(f"{x:.3f}" for x in arrays["slack"].mean(axis=0))
    )
    if "equaliser_stroke" in arrays:
        from ..equaliser import first_stop_time, stroke_reserve

        t_stop = float(first_stop_time(res, params))
        reserve = np.asarray(stroke_reserve(res, params))
        when = "no stop reached" if np.isnan(t_stop) else f"first stop at t = {t_stop:.3f} s"
        print("equaliser: stroke reserve " + ", ".join(f"{1e3 * x:.1f}" for x in reserve) + f" mm; {when}")


def save_result(path, res, arrays: dict, meta: dict, fmt: str, overwrite: bool) -> None:
    """Write a run as ``fmt``: "npz" (``arrays`` and ``meta``), "csv" or "netcdf" (via `jaxhoist.export`)."""
    import functools

    from .. import export
    from ..io import save_text, write_atomic

    if fmt == "npz":
        save_npz(path, arrays, meta, overwrite=overwrite)
    elif fmt == "csv":
        export.to_csv(res, path, writer=functools.partial(save_text, overwrite=overwrite))
    else:

        def put(p, data: bytes) -> None:
            write_atomic(p, lambda fh: fh.write(data), overwrite=overwrite)

        export.to_netcdf(res, path, meta["case"], writer=put)


def print_timing(timing: dict, cfg: SolverConfig) -> None:
    """Print `jaxhoist.timing.time_step` output as a table."""
    us, frac = timing["us_per_call"], timing["fraction_of_step"]
    print(
        f"timing: n_elements = {cfg.n_elements}, dt = {cfg.dt:g} s, {cfg.integrator}, slack {cfg.slack}; "
        f"jitted, {timing['repeats']} chained calls each (best of 5)"
    )
    labels = {
        "assemble": "assembly of the step's plan (frames.plan)",
        "factor": "factorisation (kkt.factor)",
        "solve_kkt": "KKT solve with the factor (kkt.solve_factored)",
        "rest": "rest of the step (predictor, mask, checks)",
        "step": "one full step (driver loop, stepping.step)",
        "record": "recording (stepping.sample)",
    }
    kflop = timing.get("kflop", {})
    for key in ("assemble", "factor", "solve_kkt", "rest", "step", "record"):
        flop = f"  {kflop[key]:8.1f} kflop" if key in kflop else ""
        print(f"  {labels[key]:<52s} {us[key]:9.2f} us  {frac[key]:6.3f} of a step{flop}")
    if "gflop_per_s" in timing:
        compiled = timing.get("kflop_compiled", {}).get("step")
        also = (
            "" if compiled is None else f"; the compiled step counts {compiled:.1f} kflop, fused recomputation included"
        )
        print(
            f"  achieved: {timing['gflop_per_s']:.2f} GFLOP/s (XLA's cost analysis of the step "
            f"{timing.get('kflop_source', 'compiled')} over its measured time{also})"
        )
    print(
        f"run: {timing['n_steps']} steps, compile {timing['compile_s']:.2f} s, run {timing['run_s']:.3f} s = "
        f"{timing['steps_per_s']:.0f} steps/s ({timing['run_us_per_step']:.2f} us/step incl. recording)"
    )


def cmd_config(args: argparse.Namespace) -> None:
    """``jaxhoist config --paper``: print the paper's case file, the other profiles as commented examples."""
    sys.stdout.write(casefile.to_toml(casefile.paper_case(), alternatives=True))


def frequency_case(args: argparse.Namespace) -> tuple:
    """The model of ``jaxhoist frequencies`` from ``--config`` and the options, checked before any work.

    Args:
        args: the parsed options.

    Returns:
        ``(params, profile, n_elements)``.

    Raises:
        UsageError: profile options without ``--along``, or ``--along`` with ``--lengths``.
        ValueError: a bad ``--count`` or a value over a limit of `jaxhoist.limits`.
    """
    given = profile_options_given(args)
    if given and not args.along:
        raise UsageError(f"{', '.join(given)} apply with --along only (the frequencies along a profile)")
    if args.along and args.lengths is not None:
        raise UsageError("--lengths and --along exclude each other: give fixed lengths or a profile to follow")
    case = base_case(args)
    n = args.n_elements if args.n_elements is not None else case["solver"].get("n_elements", 5)
    limits.check_model(case["params"].get("n_ropes", 2), n, LABELS)
    case["solver"], case["deviation"] = {"n_elements": n}, {}
    params, profile, _, _ = casefile.build(case, check_limits=False)
    modes = 2 * params.n_ropes * (2 * n - 1) + 3
    if not (1 <= args.count <= modes):
        raise ValueError(
            f"--count = {args.count} is invalid; it must be an integer in [1, {modes}] "
            f"(the modes of {params.n_ropes} ropes of {n} elements)"
        )
    return params, profile, n


def cmd_frequencies(args: argparse.Namespace) -> None:
    """``jaxhoist frequencies``: natural frequencies of the frozen system at given lengths or along a profile."""
    import jaxhoist as jh

    check_outputs({"--out": args.out}, args.overwrite)
    params, profile, n = frequency_case(args)
    meta = {
        "params": params.to_dict(),
        "n_elements": n,
        "count": args.count,
        "jaxhoist": jh.__version__,
        "units": "SI (s, m, Hz)",
    }
    if args.along:
        points = limits.check_count("--points", args.points, limits.MAX_DESIGNS, "points", minimum=2)
        for name, value in limits.profile_lengths(profile.to_dict()):
            limits.check_lengths(value, name)
        duration = limits.simulated_time(profile, jh.SolverConfig())
        if not np.isfinite(duration):
            raise ValueError(f"the profile's duration = {duration:g} s is not finite")
        limits.check_memory(
            limits.modal_memory(params.n_ropes, n, points),
            f"--along with --points {points} and {params.n_ropes} ropes of {n} elements",
        )
        times = np.linspace(0.0, duration, points)
        track = jh.track_modes(params, profile, times, n, count=args.count)
        meta.update(profile=profile.to_dict(), kinds=list(KINDS))
        arrays = {"t": track.t, "length": track.length, "freq_hz": track.freq_hz, "kind": track.kind}
        save_npz(args.out, arrays, meta, overwrite=args.overwrite)
        for i in sorted({0, points // 4, points // 2, 3 * points // 4, points - 1}):
            print(
                f"t = {track.t[i]:8.2f} s, l = {track.length[i]:8.1f} m: "
                + " ".join(f"{x:.3f}" for x in track.freq_hz[i])
                + " Hz"
            )
        print(f"wrote {args.out}: {points} times from 0 to {duration:g} s")
        return
    lengths = [30.0, 500.0, 1566.0] if args.lengths is None else args.lengths
    if not lengths:
        raise ValueError("--lengths must list at least one length [m]")
    for length in lengths:
        if not np.isfinite(length) or length <= 0:
            raise ValueError(f"--lengths value {length:g} is invalid; every length must be > 0 [m]")
    limits.check_lengths(lengths, "--lengths")
    limits.check_memory(limits.modal_memory(params.n_ropes, n), f"{params.n_ropes} ropes of {n} elements")
    freqs = np.stack([np.asarray(jh.natural_frequencies(params, x, n, count=args.count)) for x in lengths])
    save_npz(args.out, {"length": np.asarray(lengths), "freq_hz": freqs}, meta, overwrite=args.overwrite)
    for length, f in zip(lengths, freqs, strict=True):
        print(f"l = {length:8.1f} m: " + " ".join(f"{x:.3f}" for x in f) + " Hz")
