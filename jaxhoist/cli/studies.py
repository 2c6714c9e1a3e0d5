"""Commands over many runs: ``reproduce``, ``sweep`` and ``tolerance``."""

from __future__ import annotations

import argparse
import math

import numpy as np

from .. import limits
from ..deviation import DriveDeviation, radius_error_rope
from ..io import check_outputs, make_output_dir, prepare_output_dir, save_figure, save_json, save_npz
from ..metrics import SETTLE
from .cases import base_case, build, check_dt, check_solver_options
from .parser import LABELS, DivergedDesigns, record_every
from .single import result_arrays

#: Files written by ``jaxhoist reproduce`` (Figures 4-8, the three cases' data, the summary).
REPRODUCE_FILES = (
    "fig4_profile.png",
    "fig5_xi0.0005.png",
    "fig6_xi0.001.png",
    "fig7_xi0.0015.png",
    "fig8_frequencies.png",
    "cases.npz",
    "summary.json",
)

#: Metrics written per design by ``jaxhoist sweep``.
SWEEP_METRICS = ("tension_imbalance", "min_tension_ratio", "slack_fraction", "peak_tension")


def study_case(args: argparse.Namespace, slack: str | None = None) -> tuple:
    """``sweep`` / ``tolerance``: the case (``--config``, profile options, solver options), built and checked.

    Args:
        args: the parsed options.
        slack: a slack model the study imposes (``tolerance``: "off"), or None for the case's / ``--slack``.

    Returns:
        ``(case, params, profile, deviation, cfg)``; the case's profile as its ``to_dict()``.

    Raises:
        ValueError: a bad option, or a simulated time not beyond the metrics' settling time (5 s).
    """
    case = base_case(args)
    for opt in ("n_elements", "dt", "t_end", "slack"):
        if getattr(args, opt, None) is not None:
            case["solver"][opt] = getattr(args, opt)
    if slack is not None:
        case["solver"]["slack"] = slack
    check_solver_options(case, args)
    check_dt(case["solver"].get("dt", 1e-3))
    case["solver"]["record_every"] = record_every(0.01, case["solver"].get("dt", 1e-3))
    params, profile, dev, cfg = build(case)
    case["profile"] = profile.to_dict()
    t_sim = limits.simulated_time(profile, cfg)
    if not t_sim > SETTLE:
        which = "--t-end" if cfg.t_end is not None else "the profile's duration (set by the profile options)"
        raise ValueError(f"{which} = {t_sim:g} s must be > {SETTLE:g} s, the settling time the metrics skip")
    return case, params, profile, dev, cfg


def check_plot(path: str | None) -> None:
    """Refuse a ``--plot`` whose suffix names no figure format, before any work.

    Args:
        path: the ``--plot`` option (None: not given).

    Raises:
        ValueError: naming ``--plot``, the format and the supported ones.
    """
    if path is not None:
        from ..io import figure_format

        try:
            figure_format(path)
        except ValueError as exc:
            raise ValueError(f"--plot: {exc}") from None


def cmd_reproduce(args: argparse.Namespace) -> None:
    """``jaxhoist reproduce``: the paper's Figures 4-8, cases.npz and summary.json."""
    import jaxhoist as jh

    from .. import reproduce as rp

    check_dt(args.dt)
    limits.check_model(2, args.n_elements, LABELS)
    cfg = jh.SolverConfig(
        n_elements=args.n_elements, dt=args.dt, record_every=record_every(0.01, args.dt), formulation=args.formulation
    )
    out = prepare_output_dir(args.out, REPRODUCE_FILES, args.overwrite)  # validates; creates nothing
    limits.check_run(jh.HoistParams.paper(), jh.TrapezoidalProfile(), cfg, designs=len(rp.PAPER_XI), labels=LABELS)
    rep = rp.reproduce(cfg, progress=not args.quiet)
    make_output_dir(out)
    for name, fig in rp.figures(rep).items():
        save_figure(out / name, fig, overwrite=args.overwrite)
    arrays = result_arrays(rep.result)
    arrays["xi"] = np.asarray(rp.PAPER_XI)
    meta = {
        "params": rep.params.to_dict(),
        "profile": rep.profile.to_dict(),
        "config": rep.config.to_dict(),
        "xi": list(rp.PAPER_XI),
        "jaxhoist": jh.__version__,
        "units": "SI (m, s, N, N m, rad)",
    }
    save_npz(out / "cases.npz", arrays, meta, overwrite=args.overwrite)
    save_json(out / "summary.json", rep.summary, overwrite=args.overwrite)
    for c in rep.summary["cases"]:
        ranges = ", ".join(
            f"rope {i + 1} {lo / 1e3:.1f}..{hi / 1e3:.1f} kN"
            for i, (lo, hi) in enumerate(zip(c["tension_bottom_min_N"], c["tension_bottom_max_N"], strict=True))
        )
        print(
            f"xi = {c['xi']:g}: bottom tension after 5 s {ranges}; slack fraction "
            + ", ".join(f"{x:.3f}" for x in c["slack_fraction"])
        )
    times = ", ".join(f"{r['time_s']:.1f}" for r in rep.resonances)
    print(f"resonances at t = {times} s")
    print(f"wrote {len(REPRODUCE_FILES)} files to {out}/")


def sweep_deviations(dev: DriveDeviation, k: int, points: dict, size: int) -> DriveDeviation:
    """The designs of a sweep: the case's deviation with the swept values.

    Args:
        dev: the case's deviation (scalars or ``(k,)`` per rope).
        k: ropes.
        points: ``"xi"`` (rope 2, see ``radius_error_rope``) and/or ``"kappa_s"`` (all drums) -> ``(size,)`` [-].
        size: designs.

    Returns:
        A deviation with ``(size, k)`` xi and kappa_s and the case's per-rope lobes and alpha.
    """
    base = dev.for_ropes(k)
    xi = np.tile(np.asarray(base.xi), (size, 1))
    kappa = np.tile(np.asarray(base.kappa_s), (size, 1))
    if "xi" in points:
        xi[:, radius_error_rope(k)] = points["xi"]
    if "kappa_s" in points:
        kappa[:] = points["kappa_s"][:, None]
    return DriveDeviation(kappa_s=kappa, lobes=base.lobes, alpha=base.alpha, xi=xi)


def cmd_sweep(args: argparse.Namespace) -> None:
    """``jaxhoist sweep``: a batch over drum deviations, metrics per design; exit 3 (after writing) if any diverged."""
    import jaxhoist as jh

    from .. import metrics

    outputs = check_outputs({"--out": args.out, "--plot": args.plot}, args.overwrite)
    check_plot(args.plot)
    grids = {name: g for name, g in (("xi", args.xi), ("kappa_s", args.kappa_s)) if g is not None}
    if not grids:
        raise ValueError("give at least one grid: --xi start:stop:count and/or --kappa-s start:stop:count")
    B = math.prod(g.size for g in grids.values())
    limits.check_count("the grids (--xi x --kappa-s)", B, limits.MAX_DESIGNS, "designs")
    if args.chunk_size is not None:
        limits.check_count("--chunk-size", args.chunk_size, limits.MAX_DESIGNS, "designs per batch")
    for name, g in grids.items():  # the grids are linear: their ends bound every value
        for value in (g[0], g[-1]):
            try:
                jh.DriveDeviation(**{name: value})
            except ValueError as exc:
                raise ValueError(f"--{name.replace('_', '-')}: {exc}") from None
    case, params, profile, dev, cfg = study_case(args)
    chunk = args.chunk_size or jh.placement.default_chunk()
    limits.check_run(params, profile, cfg, designs=B, chunk=chunk, labels=LABELS)
    mesh = np.meshgrid(*grids.values(), indexing="ij")
    points = {name: m.ravel() for name, m in zip(grids, mesh, strict=True)}
    devs = sweep_deviations(dev, params.n_ropes, points, B)
    res = jh.sweep(params, profile, devs, cfg, chunk_size=args.chunk_size, progress=not args.quiet)
    values = {m: np.asarray(getattr(metrics, m)(res)) for m in SWEEP_METRICS}
    status = np.asarray(res.status)
    arrays = {
        **{k: np.asarray(v) for k, v in points.items()},
        **values,
        "status": status,
        "grid_shape": np.asarray(mesh[0].shape),
    }
    extra = {}
    if params.equaliser is not None:
        from ..equaliser import first_stop_time, stroke_reserve

        extra = {
            "stroke_reserve": np.asarray(stroke_reserve(res, params)).min(axis=-1),
            "first_stop_time": np.asarray(first_stop_time(res, params)),
        }
        arrays.update(extra)
    meta = {
        "grids": {k: v.tolist() for k, v in grids.items()},
        "case": case,
        "config": cfg.to_dict(),
        "jaxhoist": jh.__version__,
        "metrics": {
            "tension_imbalance": "max_t max_i |T_i - mean T| / mean T after 5 s [-]",
            "min_tension_ratio": "min T / (m_c g / k) after 5 s [-]",
            "slack_fraction": "fraction of samples with a slack rope [-]",
            "peak_tension": "max bottom tension after 5 s [N]",
            "status": "0: valid run, 1: diverged (its metrics are meaningless; the command exits 3)",
            **(
                {
                    "stroke_reserve": "equaliser: smallest unused stroke stroke - max_t |y_i| over the cylinders [m]",
                    "first_stop_time": "equaliser: first recorded time a cylinder is at its stop [s] (NaN: never)",
                }
                if params.equaliser is not None
                else {}
            ),
        },
    }
    save_npz(outputs["--out"], arrays, meta, overwrite=args.overwrite)
    if args.plot:
        from ..plots import sweep_figure

        save_figure(outputs["--plot"], sweep_figure(points, values, tuple(grids)), overwrite=args.overwrite)
    for i in range(min(B, 50)):
        print(
            "  ".join(f"{k} = {points[k][i]:.4g}" for k in points)
            + "  "
            + "  ".join(f"{m} = {values[m][i]:.4g}" for m in SWEEP_METRICS)
            + "".join(f"  {m} = {v[i]:.4g}" for m, v in extra.items())
            + ("  DIVERGED" if status[i] else "")
        )
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    if status.any():
        raise DivergedDesigns(
            f"{int(status.sum())} of {B} designs diverged (status = 1 in {args.out}; the others are valid)"
        )


def cmd_tolerance(args: argparse.Namespace) -> None:
    """``jaxhoist tolerance``: drum tolerances for a tension-imbalance limit."""
    import jaxhoist as jh

    from .. import design

    outputs = check_outputs({"--out": args.out, "--plot": args.plot}, args.overwrite)
    check_plot(args.plot)
    if not (math.isfinite(args.limit) and 0 < args.limit < 1):
        raise ValueError(f"--limit = {args.limit:g} must be a fraction in (0, 1), e.g. 0.10 for 10 %")
    for name, value in (("--c-xi", args.c_xi), ("--c-kappa", args.c_kappa)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value:g} must be a finite number > 0 (relative cost weight)")
    limits.check_count("--samples", args.samples, limits.MAX_DESIGNS, "drum samples", minimum=20)
    limits.check_count("--verify", args.verify, limits.MAX_DESIGNS, "fresh drums re-simulated", minimum=0)
    case, params, profile, _, cfg = study_case(args, slack="off")
    k = params.n_ropes
    limits.check_run(params, profile, cfg, designs=max(3 * k + 1, args.verify), labels=LABELS)
    samples = limits.simulated_time(profile, cfg) / cfg.dt / cfg.record_every + 1
    limits.check_memory(
        int(limits.OUTPUT_COPIES * 8 * 16 * args.samples * samples * k),
        f"--samples {args.samples} (superposed 16 x over {int(samples):,} recorded samples)",
    )
    # One set of basis runs serves both answers: the round-drum tolerance is then an exact
    # superposition (slack off, no equaliser), not a Newton iteration of full descents. The
    # basis runs in the verification's program: one compilation for both.
    chunk = design.verification_chunk(args.verify)
    basis = design.basis_responses(params, profile, cfg, progress=not args.quiet, chunk=chunk)
    linear = design.superposable(params, cfg)
    single = design.max_tolerable_xi(
        args.limit, kappa_s=0.0, params=params, profile=profile, config=cfg, basis=basis if linear else None
    )
    alloc = design.allocate_tolerances(
        args.limit,
        c_xi=args.c_xi,
        c_kappa=args.c_kappa,
        samples=args.samples,
        params=params,
        profile=profile,
        config=cfg,
        verify=args.verify,
        progress=not args.quiet,
        basis=basis,
    )
    stroke = None
    if params.equaliser is not None:
        from ..stroke_design import max_stroke_xi

        stroke = max_stroke_xi(params, kappa_s=0.0, profile=profile, config=cfg)
    R = float(params.R)
    out = {
        "limit": args.limit,
        "max_tolerable_xi_round_drums": {
            "xi": single.xi,
            "radius_error_mm": None if single.xi is None else 1e3 * single.xi * R,
            "message": single.message,
        },
        "allocation": {
            "t_xi": alloc.t_xi,
            "t_kappa": alloc.t_kappa,
            "cost": alloc.cost,
            "radius_tolerance_mm": 1e3 * alloc.t_xi * R,
            "roundness_tolerance_mm": 1e3 * alloc.t_kappa * R,
            "p95_design_sample": alloc.p95,
            "p95_upper_confidence_bound": alloc.p95_bound,
            "confidence": alloc.confidence,
            "diameter_tolerance_mm": 2e3 * alloc.t_xi * R,
            "samples": args.samples,
            "p95_fresh_sample_16x": alloc.fresh_p95,
            "p95_verification_resimulated": alloc.verify_p95,
            "verification_drums": args.verify,
            "superposition_max_abs_error": alloc.verify_max_abs_error,
            "history": alloc.history,
        },
        "config": cfg.to_dict(),
        "case": case,
        "jaxhoist": jh.__version__,
    }
    if stroke is not None:
        out["equaliser"] = params.equaliser.to_dict()
        out["max_xi_within_stroke"] = {
            "xi": stroke.xi,
            "radius_error_mm": None if stroke.xi is None else 1e3 * stroke.xi * R,
            "message": stroke.message,
        }
    save_json(outputs["--out"], out, overwrite=args.overwrite)
    if args.plot:
        from ..plots import tolerance_figure

        save_figure(outputs["--plot"], tolerance_figure(alloc, R), overwrite=args.overwrite)
    print(single.message)
    if stroke is not None:
        print(stroke.message)
    print(
        f"joint tolerances for P95 imbalance <= {100 * args.limit:.1f} %: radius +-{1e3 * alloc.t_xi * R:.3f} mm "
        f"(xi {alloc.t_xi:.3g}), out-of-roundness {1e3 * alloc.t_kappa * R:.3f} mm (kappa_s {alloc.t_kappa:.3g}); "
        f"P95 design {100 * alloc.p95:.2f} % (95 % upper bound {100 * (alloc.p95_bound or alloc.p95):.2f} %), "
        f"fresh 16x sample {100 * alloc.fresh_p95:.2f} %, "
        f"re-simulated {100 * (alloc.verify_p95 or float('nan')):.2f} % ({args.verify} drums)"
    )
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
