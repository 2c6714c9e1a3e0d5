"""Commands on one run: ``simulate``, ``frequencies`` and ``config``."""

from __future__ import annotations

import sys

import numpy as np

from .. import casefile
from ..io import check_outputs, save_npz
from .cases import case_from_args
from .parser import RESULT_KEYS, UsageError


def result_arrays(res) -> dict:
    """The saved fields of a :class:`jaxhoist.Result` as NumPy arrays."""
    return {k: np.asarray(getattr(res, k)) for k in RESULT_KEYS}


def run_meta(case: dict) -> dict:
    """The ``meta`` stored in every output of a run: its case, version and units."""
    import jaxhoist as jh

    return {"case": case, "jaxhoist": jh.__version__, "units": "SI (m, s, N, N m, rad)"}


def cmd_simulate(args) -> None:
    """``jaxhoist simulate``: one run to an .npz (or a timing report)."""
    import jaxhoist as jh

    if args.out is None and not args.timing:
        raise UsageError("the following arguments are required: --out")
    check_outputs({"--out": args.out}, args.overwrite)
    case = case_from_args(args)
    params, profile, dev, cfg = casefile.build(case)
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
    save_npz(args.out, arrays, run_meta(case), overwrite=args.overwrite)
    T = arrays["tension_bottom"]
    print(
        f"wrote {args.out}: {T.shape[0]} samples, t = 0..{arrays['t'][-1]:.3f} s, "
        f"bottom tension {T.min() / 1e3:.1f}..{T.max() / 1e3:.1f} kN, slack fraction "
        + ", ".join(f"{x:.3f}" for x in arrays["slack"].mean(axis=0))
    )


def print_timing(timing: dict, cfg) -> None:
    """Print :func:`jaxhoist.timing.time_step` output as a table."""
    us, frac = timing["us_per_call"], timing["fraction_of_step"]
    print(
        f"timing: n_elements = {cfg.n_elements}, dt = {cfg.dt:g} s, {cfg.integrator}, slack {cfg.slack}; "
        f"jitted, {timing['repeats']} chained calls each (best of 5)"
    )
    labels = {
        "assemble": "matrix assembly (assembly.assemble)",
        "solve_kkt": "KKT solve (kkt.solve_kkt)",
        "rest": "rest of the step (frame, predictor, mask, checks)",
        "step": "one full step (stepping.step)",
        "record": "recording (stepping.sample)",
    }
    for key in ("assemble", "solve_kkt", "rest", "step", "record"):
        print(f"  {labels[key]:<52s} {us[key]:9.2f} us  {frac[key]:6.3f} of a step")
    print(
        f"run: {timing['n_steps']} steps, compile {timing['compile_s']:.2f} s, run {timing['run_s']:.3f} s = "
        f"{timing['steps_per_s']:.0f} steps/s ({timing['run_us_per_step']:.2f} us/step incl. recording)"
    )


def cmd_config(args) -> None:
    """``jaxhoist config --paper``: print the paper's case file."""
    sys.stdout.write(casefile.to_toml(casefile.paper_case()))


def cmd_frequencies(args) -> None:
    """``jaxhoist frequencies``: natural frequencies of the frozen system at given lengths."""
    import jaxhoist as jh

    check_outputs({"--out": args.out}, args.overwrite)
    params = jh.HoistParams.paper()
    if not args.lengths:
        raise ValueError("--lengths must list at least one length [m]")
    for length in args.lengths:
        if not np.isfinite(length) or length <= 0:
            raise ValueError(f"--lengths value {length:g} is invalid; every length must be > 0 [m]")
    freqs = np.stack(
        [np.asarray(jh.natural_frequencies(params, x, args.n_elements, count=args.count)) for x in args.lengths]
    )
    meta = {"params": params.to_dict(), "n_elements": args.n_elements, "count": args.count}
    save_npz(args.out, {"length": np.asarray(args.lengths), "freq_hz": freqs}, meta, overwrite=args.overwrite)
    for length, f in zip(args.lengths, freqs, strict=True):
        print(f"l = {length:8.1f} m: " + " ".join(f"{x:.3f}" for x in f) + " Hz")
