"""Command-line interface: ``jaxhoist reproduce``, ``simulate`` and ``frequencies``."""
from __future__ import annotations

import argparse
import sys

import numpy as np

from .elements import FORMULATIONS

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


def _grid(text):
    """start:stop:count -> numpy grid (count >= 1); a single number is a one-point grid."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return np.array([float(parts[0])])
        if len(parts) == 3:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n >= 1:
                return np.linspace(a, b, n)
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected start:stop:count (count >= 1 integer) or a number, got {text!r}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxhoist", description="Simulate parallel multi-rope hoists (Cao et al. 2017).")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="simulate one descent and write an .npz")
    s.add_argument("--config", default=None, help="case file (TOML, see 'jaxhoist config --paper')")
    s.add_argument("--from", dest="from_run", default=None, help="repeat the run recorded in an output .npz")
    s.add_argument("--xi", type=float, default=None, help="radius-error coefficient of rope 2 [-] (paper: 0.001)")
    s.add_argument("--kappa-s", type=float, default=None, help="out-of-roundness kappa_s [-] (paper: 0.001)")
    s.add_argument("--n-elements", type=int, default=None, help="elements per rope (default 5)")
    s.add_argument("--dt", type=float, default=None, help="time step [s] (default 1e-3)")
    s.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    s.add_argument("--record-dt", type=float, default=None, help="recording interval [s] (default 0.01)")
    s.add_argument("--v-max", type=float, default=None, help="cruise speed [m/s] (default 16)")
    s.add_argument("--a-max", type=float, default=None, help="acceleration [m/s^2] (default 1)")
    s.add_argument("--l0", type=float, default=None, help="initial rope length [m] (default 30)")
    s.add_argument("--l-max", type=float, default=None, help="final rope length [m] (default 1566)")
    s.add_argument("--slack", choices=("hard", "smooth", "off"), default=None, help="slack model (default hard)")
    s.add_argument("--formulation", choices=FORMULATIONS, default=None,
                   help="element matrices: the paper's Appendix or the consistent weak form (default paper)")
    s.add_argument("--integrator", choices=("newmark", "generalized_alpha"), default=None,
                   help="time integrator (default newmark: average acceleration)")
    s.add_argument("--rho-inf", type=float, default=None,
                   help="generalized_alpha spectral radius at infinity in [0, 1] (default 1 = no dissipation)")
    s.add_argument("--record", choices=("point", "mean"), default=None,
                   help="samples: the state at each recorded step, or the mean over each interval (default point)")
    s.add_argument("--profile", action="store_true",
                   help="print where the time per step goes (assembly, KKT solve, step, recording) and the run's "
                        "compile time and steps/s; --out is then optional")
    s.add_argument("--out", default=None, help="output .npz file (required unless --profile)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    s.add_argument("--quiet", action="store_true", help="no progress line")

    cf = sub.add_parser("config", help="print a case file template")
    cf.add_argument("--paper", action="store_true", required=True, help="the paper's case (Table 1, xi = 0.001)")

    r = sub.add_parser("reproduce", help="the paper's Figures 4-8, cases.npz and summary.json")
    r.add_argument("--out", default="figures", help="output directory (default figures/)")
    r.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    r.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    r.add_argument("--formulation", choices=FORMULATIONS, default="paper",
                   help="element matrices: the paper's Appendix or the consistent weak form (default paper)")
    r.add_argument("--overwrite", action="store_true", help="replace existing output files")
    r.add_argument("--quiet", action="store_true", help="no progress line")

    w = sub.add_parser("sweep", help="batch sweep over drum deviations, metrics per point")
    w.add_argument("--xi", type=_grid, default=None, help="radius-error grid start:stop:count (rope 2)")
    w.add_argument("--kappa-s", type=_grid, default=None, help="out-of-roundness grid start:stop:count")
    w.add_argument("--n-elements", type=int, default=5, help="elements per rope (default 5)")
    w.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    w.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    w.add_argument("--slack", choices=("hard", "smooth", "off"), default="hard", help="slack model (default hard)")
    w.add_argument("--chunk-size", type=int, default=32, help="designs per compiled batch (default 32)")
    w.add_argument("--out", required=True, help="output .npz file")
    w.add_argument("--plot", default=None, help="also plot each metric against the swept parameter (PNG)")
    w.add_argument("--overwrite", action="store_true", help="replace existing output files")
    w.add_argument("--quiet", action="store_true", help="no progress line")

    tl = sub.add_parser("tolerance", help="drum tolerance design for a tension-imbalance limit")
    tl.add_argument("--limit", type=float, default=0.10, help="allowed peak imbalance (default 0.10 = 10%%)")
    tl.add_argument("--samples", type=int, default=64, help="drum samples in the design (default 64)")
    tl.add_argument("--verify", type=int, default=16, help="fresh drums re-simulated to verify (default 16)")
    tl.add_argument("--c-xi", type=float, default=1.0, help="cost weight of the radius tolerance (default 1)")
    tl.add_argument("--c-kappa", type=float, default=1.0, help="cost weight of the roundness tolerance (default 1)")
    tl.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default: whole descent)")
    tl.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 1e-3)")
    tl.add_argument("--out", required=True, help="output .json file")
    tl.add_argument("--plot", default=None, help="also plot the design (PNG)")
    tl.add_argument("--overwrite", action="store_true", help="replace existing output files")
    tl.add_argument("--quiet", action="store_true", help="no progress line")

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


def _case_from_args(args) -> dict:
    """Paper defaults, then --from, then --config, then the explicit options (highest)."""
    from . import config as case_io

    case = case_io.paper_case()
    case["solver"]["record_every"] = 10
    if args.from_run:
        case = case_io.merge(case, case_io.from_npz(args.from_run))
    if args.config:
        case = case_io.merge(case, case_io.load(args.config))
    over = {"profile": {}, "deviation": {}, "solver": {}}
    for opt, key in (("l0", "l0"), ("l_max", "l_max"), ("v_max", "v_max"), ("a_max", "a_max")):
        if getattr(args, opt) is not None:
            over["profile"][key] = getattr(args, opt)
    if args.kappa_s is not None:
        over["deviation"]["kappa_s"] = args.kappa_s
    if args.xi is not None:
        k = case["params"].get("n_ropes", 2)
        xis = [0.0] * k
        xis[1 if k > 1 else 0] = args.xi
        over["deviation"]["xi"] = xis
    for opt in ("n_elements", "dt", "t_end", "slack", "formulation", "integrator", "rho_inf", "record"):
        if getattr(args, opt) is not None:
            over["solver"][opt] = getattr(args, opt)
    if any(over["profile"]) and case["profile"].get("kind") != "trapezoidal":
        raise ValueError("--l0/--l-max/--v-max/--a-max apply to a trapezoidal profile only")
    if args.rho_inf is not None and {**case["solver"], **over["solver"]}.get("integrator") != "generalized_alpha":
        raise ValueError("--rho-inf applies to --integrator generalized_alpha only")
    case = case_io.merge(case, over)
    dt = case["solver"].get("dt", 1e-3)
    if not (isinstance(dt, (int, float)) and dt > 0):
        raise ValueError(f"solver.dt = {dt!r} must be > 0 [s]")
    if args.record_dt is not None:
        case["solver"]["record_every"] = _record_every(args.record_dt, dt)
    return case


def _cmd_simulate(args):
    import jaxhoist as jh
    from . import config as case_io
    from .io import check_writable, save_npz

    if args.out is None and not args.profile:
        raise _UsageError("the following arguments are required: --out")
    if args.out is not None:
        check_writable(args.out, args.overwrite)
    case = _case_from_args(args)
    params, profile, dev, cfg = case_io.build(case)
    if args.profile:
        from .profiling import _profile
        from .simulate import _check_finite

        prof, res = _profile(params, profile, dev, cfg, repeats=200)
        _print_profile(prof, cfg)
        if args.out is None:
            return
        _check_finite(res)
    else:
        res = jh.simulate(params, profile, dev, cfg, progress=not args.quiet)
    meta = {"case": case, "jaxhoist": jh.__version__, "units": "SI (m, s, N, N m, rad)"}
    arrays = {k: np.asarray(getattr(res, k)) for k in RESULT_KEYS}
    save_npz(args.out, arrays, meta, overwrite=args.overwrite)
    T = arrays["tension_bottom"]
    print(f"wrote {args.out}: {T.shape[0]} samples, t = 0..{arrays['t'][-1]:.3f} s, "
          f"bottom tension {T.min() / 1e3:.1f}..{T.max() / 1e3:.1f} kN, slack fraction "
          + ", ".join(f"{x:.3f}" for x in arrays["slack"].mean(axis=0)))


def _print_profile(prof, cfg):
    us, frac = prof["us_per_call"], prof["fraction_of_step"]
    print(f"profile: n_elements = {cfg.n_elements}, dt = {cfg.dt:g} s, {cfg.integrator}, slack {cfg.slack}; "
          f"jitted, {prof['repeats']} chained calls each (best of 5)")
    labels = {"assemble": "matrix assembly (assembly.assemble)", "solve_kkt": "KKT solve (constraints.solve_kkt)",
              "rest": "rest of the step (frame, predictor, mask, checks)", "step": "one full step (_step)",
              "record": "recording (_record)"}
    for key in ("assemble", "solve_kkt", "rest", "step", "record"):
        print(f"  {labels[key]:<52s} {us[key]:9.2f} us  {frac[key]:6.3f} of a step")
    print(f"run: {prof['n_steps']} steps, compile {prof['compile_s']:.2f} s, run {prof['run_s']:.3f} s = "
          f"{prof['steps_per_s']:.0f} steps/s ({prof['run_us_per_step']:.2f} us/step incl. recording)")


def _cmd_config(args):
    from . import config as case_io

    sys.stdout.write(case_io.to_toml(case_io.paper_case()))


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
    cfg = jh.SolverConfig(n_elements=args.n_elements, dt=args.dt, record_every=_record_every(0.01, args.dt),
                          formulation=args.formulation)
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


SWEEP_METRICS = ("tension_imbalance", "min_tension_ratio", "slack_fraction", "peak_tension")


def _cmd_sweep(args):
    import jax
    import jax.numpy as jnp

    import jaxhoist as jh
    from . import metrics
    from .io import check_writable, save_npz

    check_writable(args.out, args.overwrite)
    if args.plot:
        check_writable(args.plot, args.overwrite)
    grids = {name: g for name, g in (("xi", args.xi), ("kappa_s", args.kappa_s)) if g is not None}
    if not grids:
        raise ValueError("give at least one grid: --xi start:stop:count and/or --kappa-s start:stop:count")
    mesh = np.meshgrid(*grids.values(), indexing="ij")
    points = {name: m.ravel() for name, m in zip(grids, mesh)}
    B = mesh[0].size
    xi = jnp.asarray(points.get("xi", np.full(B, 0.001)))
    ks = jnp.asarray(points.get("kappa_s", np.full(B, 0.001)))
    devs = jax.vmap(lambda x, kk: jh.DriveDeviation.paper(xi=x, kappa_s=kk))(xi, ks)
    if args.dt <= 0:
        raise ValueError(f"--dt = {args.dt:g} s must be > 0")
    cfg = jh.SolverConfig(n_elements=args.n_elements, dt=args.dt, t_end=args.t_end,
                          record_every=_record_every(0.01, args.dt), slack=args.slack)
    res = jh.sweep(jh.HoistParams.paper(), jh.TrapezoidalProfile(), devs, cfg, chunk_size=args.chunk_size,
                   progress=not args.quiet)
    values = {m: np.asarray(getattr(metrics, m)(res)) for m in SWEEP_METRICS}
    arrays = {**{k: np.asarray(v) for k, v in points.items()}, **values,
              "grid_shape": np.asarray(mesh[0].shape)}
    meta = {"grids": {k: v.tolist() for k, v in grids.items()}, "config": cfg.__dict__,
            "metrics": {"tension_imbalance": "max_t max_i |T_i - mean T| / mean T after 5 s [-]",
                        "min_tension_ratio": "min T / (m_c g / k) after 5 s [-]",
                        "slack_fraction": "fraction of samples with a slack rope [-]",
                        "peak_tension": "max bottom tension after 5 s [N]"}}
    save_npz(args.out, arrays, meta, overwrite=args.overwrite)
    if args.plot:
        from .plots import sweep_figure
        fig = sweep_figure(points, values, tuple(grids))
        _save_figure(fig, args.plot)
    for i in range(min(B, 50)):
        print("  ".join(f"{k} = {points[k][i]:.4g}" for k in points) + "  "
              + "  ".join(f"{m} = {values[m][i]:.4g}" for m in SWEEP_METRICS))
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))


def _save_figure(fig, path):
    import os
    from pathlib import Path

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def _cmd_tolerance(args):
    import json
    import os
    from pathlib import Path

    import jaxhoist as jh
    from . import design
    from .io import check_writable

    check_writable(args.out, args.overwrite)
    if args.plot:
        check_writable(args.plot, args.overwrite)
    if args.dt <= 0:
        raise ValueError(f"--dt = {args.dt:g} s must be > 0")
    cfg = design.DESIGN_CONFIG.replace(dt=args.dt, t_end=args.t_end, record_every=_record_every(0.01, args.dt))
    single = design.max_tolerable_xi(args.limit, kappa_s=0.0, config=cfg)
    alloc = design.allocate_tolerances(args.limit, c_xi=args.c_xi, c_kappa=args.c_kappa, samples=args.samples,
                                       config=cfg, verify=args.verify, progress=not args.quiet)
    R = float(jh.HoistParams.paper().R)
    out = {
        "limit": args.limit,
        "max_tolerable_xi_round_drums": {"xi": single.xi, "radius_error_mm": None if single.xi is None else 1e3 * single.xi * R,
                                         "message": single.message},
        "allocation": {"t_xi": alloc.t_xi, "t_kappa": alloc.t_kappa, "cost": alloc.cost,
                       "radius_tolerance_mm": 1e3 * alloc.t_xi * R, "roundness_tolerance_mm": 1e3 * alloc.t_kappa * R,
                       "p95_design_sample": alloc.p95, "samples": args.samples,
                       "p95_fresh_sample_16x": alloc.fresh_p95,
                       "p95_verification_resimulated": alloc.verify_p95, "verification_drums": args.verify,
                       "superposition_max_abs_error": alloc.verify_max_abs_error, "history": alloc.history},
        "config": cfg.__dict__,
    }
    tmp = Path(args.out).with_name(f".{Path(args.out).name}.tmp")
    tmp.write_text(json.dumps(out, indent=2))
    os.replace(tmp, args.out)
    if args.plot:
        from .plots import tolerance_figure
        _save_figure(tolerance_figure(alloc, R), args.plot)
    print(single.message)
    print(f"joint tolerances for P95 imbalance <= {100 * args.limit:.1f} %: radius +-{1e3 * alloc.t_xi * R:.3f} mm "
          f"(xi {alloc.t_xi:.3g}), out-of-roundness {1e3 * alloc.t_kappa * R:.3f} mm (kappa_s {alloc.t_kappa:.3g}); "
          f"P95 design {100 * alloc.p95:.2f} %, fresh 16x sample {100 * alloc.fresh_p95:.2f} %, "
          f"re-simulated {100 * (alloc.verify_p95 or float('nan')):.2f} % ({args.verify} drums)")
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))


def jax_tree_index(tree, i):
    import jax

    return jax.tree_util.tree_map(lambda x: x[i], tree)


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        {"simulate": _cmd_simulate, "frequencies": _cmd_frequencies, "reproduce": _cmd_reproduce,
         "sweep": _cmd_sweep, "tolerance": _cmd_tolerance, "config": _cmd_config}[args.command](args)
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
