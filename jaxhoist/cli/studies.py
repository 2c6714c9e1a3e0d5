"""Commands over many runs: ``reproduce``, ``sweep`` and ``tolerance``."""

from __future__ import annotations

import numpy as np

from ..io import check_outputs, make_output_dir, prepare_output_dir, save_figure, save_json, save_npz
from .parser import record_every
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


def check_dt(dt: float) -> None:
    """Refuse a non-positive or non-finite time step."""
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"--dt = {dt:g} s must be a finite number > 0")


def cmd_reproduce(args) -> None:
    """``jaxhoist reproduce``: the paper's Figures 4-8, cases.npz and summary.json."""
    import jaxhoist as jh

    from .. import reproduce as rp

    check_dt(args.dt)
    cfg = jh.SolverConfig(
        n_elements=args.n_elements, dt=args.dt, record_every=record_every(0.01, args.dt), formulation=args.formulation
    )
    out = prepare_output_dir(args.out, REPRODUCE_FILES, args.overwrite)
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


def cmd_sweep(args) -> None:
    """``jaxhoist sweep``: a batch over drum deviations, metrics per design."""
    import jax
    import jax.numpy as jnp

    import jaxhoist as jh

    from .. import metrics

    outputs = check_outputs({"--out": args.out, "--plot": args.plot}, args.overwrite)
    grids = {name: g for name, g in (("xi", args.xi), ("kappa_s", args.kappa_s)) if g is not None}
    if not grids:
        raise ValueError("give at least one grid: --xi start:stop:count and/or --kappa-s start:stop:count")
    check_dt(args.dt)
    mesh = np.meshgrid(*grids.values(), indexing="ij")
    points = {name: m.ravel() for name, m in zip(grids, mesh, strict=True)}
    B = mesh[0].size
    xi = jnp.asarray(points.get("xi", np.full(B, 0.001)))
    ks = jnp.asarray(points.get("kappa_s", np.full(B, 0.001)))
    devs = jax.vmap(lambda x, kk: jh.DriveDeviation.paper(xi=x, kappa_s=kk))(xi, ks)
    cfg = jh.SolverConfig(
        n_elements=args.n_elements, dt=args.dt, t_end=args.t_end, record_every=record_every(0.01, args.dt),
        slack=args.slack,
    )
    res = jh.sweep(jh.HoistParams.paper(), jh.TrapezoidalProfile(), devs, cfg, chunk_size=args.chunk_size,
                   progress=not args.quiet)
    values = {m: np.asarray(getattr(metrics, m)(res)) for m in SWEEP_METRICS}
    status = np.asarray(res.status)
    arrays = {**{k: np.asarray(v) for k, v in points.items()}, **values, "status": status,
              "grid_shape": np.asarray(mesh[0].shape)}
    meta = {
        "grids": {k: v.tolist() for k, v in grids.items()},
        "config": cfg.to_dict(),
        "metrics": {
            "tension_imbalance": "max_t max_i |T_i - mean T| / mean T after 5 s [-]",
            "min_tension_ratio": "min T / (m_c g / k) after 5 s [-]",
            "slack_fraction": "fraction of samples with a slack rope [-]",
            "peak_tension": "max bottom tension after 5 s [N]",
            "status": "0: valid run, 1: diverged (its metrics are meaningless)",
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
            + ("  DIVERGED" if status[i] else "")
        )
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    if status.any():
        raise FloatingPointError(f"{int(status.sum())} of {B} designs diverged (status = 1 in {args.out})")


def cmd_tolerance(args) -> None:
    """``jaxhoist tolerance``: drum tolerances for a tension-imbalance limit."""
    import jaxhoist as jh

    from .. import design

    outputs = check_outputs({"--out": args.out, "--plot": args.plot}, args.overwrite)
    check_dt(args.dt)
    if args.verify < 0:
        raise ValueError(f"--verify = {args.verify} must be >= 0 (fresh drums re-simulated)")
    cfg = design.DESIGN_CONFIG.replace(dt=args.dt, t_end=args.t_end, record_every=record_every(0.01, args.dt))
    single = design.max_tolerable_xi(args.limit, kappa_s=0.0, config=cfg)
    alloc = design.allocate_tolerances(args.limit, c_xi=args.c_xi, c_kappa=args.c_kappa, samples=args.samples,
                                       config=cfg, verify=args.verify, progress=not args.quiet)
    R = float(jh.HoistParams.paper().R)
    out = {
        "limit": args.limit,
        "max_tolerable_xi_round_drums": {
            "xi": single.xi,
            "radius_error_mm": None if single.xi is None else 1e3 * single.xi * R,
            "message": single.message,
        },
        "allocation": {
            "t_xi": alloc.t_xi, "t_kappa": alloc.t_kappa, "cost": alloc.cost,
            "radius_tolerance_mm": 1e3 * alloc.t_xi * R, "roundness_tolerance_mm": 1e3 * alloc.t_kappa * R,
            "p95_design_sample": alloc.p95, "samples": args.samples, "p95_fresh_sample_16x": alloc.fresh_p95,
            "p95_verification_resimulated": alloc.verify_p95, "verification_drums": args.verify,
            "superposition_max_abs_error": alloc.verify_max_abs_error, "history": alloc.history,
        },
        "config": cfg.to_dict(),
    }
    save_json(outputs["--out"], out, overwrite=args.overwrite)
    if args.plot:
        from ..plots import tolerance_figure

        save_figure(outputs["--plot"], tolerance_figure(alloc, R), overwrite=args.overwrite)
    print(single.message)
    print(
        f"joint tolerances for P95 imbalance <= {100 * args.limit:.1f} %: radius +-{1e3 * alloc.t_xi * R:.3f} mm "
        f"(xi {alloc.t_xi:.3g}), out-of-roundness {1e3 * alloc.t_kappa * R:.3f} mm (kappa_s {alloc.t_kappa:.3g}); "
        f"P95 design {100 * alloc.p95:.2f} %, fresh 16x sample {100 * alloc.fresh_p95:.2f} %, "
        f"re-simulated {100 * (alloc.verify_p95 or float('nan')):.2f} % ({args.verify} drums)"
    )
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
