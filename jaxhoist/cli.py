"""Command-line interface: ``jaxhoist reproduce``, ``simulate`` and ``frequencies``."""
from __future__ import annotations

import argparse
import sys

import numpy as np

RESULT_KEYS = ("t", "length", "tension_bottom", "tension_top", "torque_top", "torque_bottom",
               "conveyance_disp", "conveyance_acc", "slack", "deviation")


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2, no usage dump
        raise _UsageError(message)


def _float_list(text):
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxhoist", description="Simulate parallel multi-rope hoists (Cao et al. 2017).")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="simulate one descent and write an .npz")
    s.add_argument("--xi", type=float, default=0.001, help="radius-error coefficient of rope 2 [-] (default 0.001)")
    s.add_argument("--kappa-s", type=float, default=0.001, help="out-of-roundness kappa_s [-] (default 0.001)")
    s.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    s.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    s.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    s.add_argument("--record-dt", type=float, default=0.01, help="recording interval [s] (default 0.01)")
    s.add_argument("--v-max", type=float, default=16.0, help="cruise speed [m/s] (default 16)")
    s.add_argument("--a-max", type=float, default=1.0, help="acceleration [m/s^2] (default 1)")
    s.add_argument("--l0", type=float, default=30.0, help="initial rope length [m] (default 30)")
    s.add_argument("--l-max", type=float, default=1566.0, help="final rope length [m] (default 1566)")
    s.add_argument("--slack", choices=("hard", "smooth", "off"), default="hard", help="slack model (default hard)")
    s.add_argument("--out", required=True, help="output .npz file")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    s.add_argument("--quiet", action="store_true", help="no progress line")

    r = sub.add_parser("reproduce", help="the paper's Figures 4-8, cases.npz and summary.json")
    r.add_argument("--out", default="figures", help="output directory (default figures/)")
    r.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    r.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    r.add_argument("--overwrite", action="store_true", help="replace existing output files")
    r.add_argument("--quiet", action="store_true", help="no progress line")

    f = sub.add_parser("frequencies", help="natural frequencies of the frozen system")
    f.add_argument("--lengths", type=_float_list, default=[30.0, 500.0, 1566.0], help="rope lengths [m], comma-separated")
    f.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    f.add_argument("--count", type=int, default=8, help="lowest frequencies to keep (default 8)")
    f.add_argument("--out", required=True, help="output .npz file")
    f.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    return p


def _record_every(record_dt, dt):
    ratio = record_dt / dt
    n = int(round(ratio))
    if record_dt <= 0 or n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"--record-dt = {record_dt:g} s must be a positive whole multiple of --dt = {dt:g} s")
    return n


def _cmd_simulate(args):
    import jaxhoist as jh
    from .io import check_writable, save_npz

    check_writable(args.out, args.overwrite)
    params = jh.HoistParams.paper()
    profile = jh.TrapezoidalProfile(l0=args.l0, l_max=args.l_max, v_max=args.v_max, a_max=args.a_max)
    dev = jh.DriveDeviation.paper(xi=args.xi, kappa_s=args.kappa_s)
    if args.dt <= 0:
        raise ValueError(f"--dt = {args.dt:g} s must be > 0")
    cfg = jh.SolverConfig(n_elements=args.n_elements, dt=args.dt, t_end=args.t_end,
                          record_every=_record_every(args.record_dt, args.dt), slack=args.slack)
    res = jh.simulate(params, profile, dev, cfg, progress=not args.quiet)
    meta = {"params": params.to_dict(), "profile": profile.to_dict(), "deviation": dev.to_dict(),
            "config": cfg.__dict__, "jaxhoist": jh.__version__, "units": "SI (m, s, N, N m, rad)"}
    arrays = {k: np.asarray(getattr(res, k)) for k in RESULT_KEYS}
    save_npz(args.out, arrays, meta, overwrite=args.overwrite)
    T = arrays["tension_bottom"]
    print(f"wrote {args.out}: {T.shape[0]} samples, t = 0..{arrays['t'][-1]:.3f} s, "
          f"bottom tension {T.min() / 1e3:.1f}..{T.max() / 1e3:.1f} kN, slack fraction "
          + ", ".join(f"{x:.3f}" for x in arrays["slack"].mean(axis=0)))


def _cmd_frequencies(args):
    import jaxhoist as jh
    from .io import check_writable, save_npz

    check_writable(args.out, args.overwrite)
    params = jh.HoistParams.paper()
    if not args.lengths:
        raise ValueError("--lengths must list at least one length [m]")
    for l in args.lengths:
        if not np.isfinite(l) or l <= 0:
            raise ValueError(f"--lengths value {l:g} is invalid; every length must be > 0 [m]")
    freqs = np.stack([np.asarray(jh.natural_frequencies(params, l, args.n_elements, count=args.count))
                      for l in args.lengths])
    meta = {"params": params.to_dict(), "n_elements": args.n_elements, "count": args.count}
    save_npz(args.out, {"length": np.asarray(args.lengths), "freq_hz": freqs}, meta, overwrite=args.overwrite)
    for l, f in zip(args.lengths, freqs):
        print(f"l = {l:8.1f} m: " + " ".join(f"{x:.3f}" for x in f) + " Hz")


REPRODUCE_FILES = ("fig4_profile.png", "fig5_xi0.0005.png", "fig6_xi0.001.png", "fig7_xi0.0015.png",
                   "fig8_frequencies.png", "cases.npz", "summary.json")


def _cmd_reproduce(args):
    import json
    import os
    from pathlib import Path

    import jaxhoist as jh
    from . import reproduce as rp
    from .io import check_writable, save_npz

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in REPRODUCE_FILES:
        check_writable(out / name, args.overwrite)
    if args.dt <= 0:
        raise ValueError(f"--dt = {args.dt:g} s must be > 0")
    cfg = jh.SolverConfig(n_elements=args.n_elements, dt=args.dt, record_every=_record_every(0.01, args.dt))
    params, profile, devs, cfg, res = rp.paper_cases(cfg=cfg, progress=not args.quiet)
    track = rp.track_modes(params, profile, np.linspace(0.0, float(profile.duration), 225), args.n_elements)
    v = np.asarray(profile.kinematics(track.t)[1])
    exc = np.asarray(jh.DriveDeviation.paper().excitation_frequencies(v, float(params.R)))
    reson = rp.resonances(track, exc)
    summary = {"cases": rp.summarize(res, rp.PAPER_XI, reson), "resonances": reson,
               "config": cfg.__dict__, "settling_time_s": rp.SETTLE}

    from . import plots

    t = np.asarray(res.t[0])
    figs = {"fig4_profile.png": plots.profile_figure(profile)}
    for c, (xi, name) in enumerate(zip(rp.PAPER_XI, REPRODUCE_FILES[1:4])):
        case = jax_tree_index(res, c)
        figs[name] = plots.case_figure(t, case, xi, title=f"Figure {5 + c}: xi = {xi:g}")
    figs["fig8_frequencies.png"] = plots.frequency_figure(track, exc, reson)
    for name, fig in figs.items():
        tmp = out / f".{name}.tmp.png"
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, out / name)
    arrays = {k: np.asarray(getattr(res, k)) for k in RESULT_KEYS}
    arrays["xi"] = np.asarray(rp.PAPER_XI)
    meta = {"params": params.to_dict(), "profile": profile.to_dict(), "config": cfg.__dict__,
            "xi": list(rp.PAPER_XI), "jaxhoist": jh.__version__, "units": "SI (m, s, N, N m, rad)"}
    save_npz(out / "cases.npz", arrays, meta, overwrite=args.overwrite)
    tmp = out / ".summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, out / "summary.json")
    for c in summary["cases"]:
        print(f"xi = {c['xi']:g}: bottom tension after 5 s "
              + ", ".join(f"rope {i + 1} {lo / 1e3:.1f}..{hi / 1e3:.1f} kN" for i, (lo, hi) in
                          enumerate(zip(c["tension_bottom_min_N"], c["tension_bottom_max_N"])))
              + f"; slack fraction {', '.join(f'{x:.3f}' for x in c['slack_fraction'])}")
    times = ", ".join(f"{r['time_s']:.1f}" for r in reson)
    print(f"resonances at t = {times} s")
    print(f"wrote {len(REPRODUCE_FILES)} files to {out}/")


def jax_tree_index(tree, i):
    import jax

    return jax.tree_util.tree_map(lambda x: x[i], tree)


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        {"simulate": _cmd_simulate, "frequencies": _cmd_frequencies, "reproduce": _cmd_reproduce}[args.command](args)
    except _UsageError as exc:
        print(f"jaxhoist: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, TypeError, FileExistsError, FileNotFoundError) as exc:
        print(f"jaxhoist: error: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"jaxhoist: {exc}; nothing written", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
