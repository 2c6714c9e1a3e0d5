"""Benchmarks: ``python -m benchmarks [--quick]``; writes benchmarks/results.json and RESULTS.md.

Everything is measured side by side in one run (shared, noisy machines): ratios first,
absolute times as context. Each comparison first checks that the implementations agree.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax

from jaxhoist.cli.app import usable_cores  # importing the command line runs no JAX operation

# One CPU device per core, as the command line sets it up (jaxhoist.cli.app.use_cores): sweeps
# that name no devices shard over them. Before any JAX operation (the imports below make arrays).
jax.config.update("jax_num_cpu_devices", usable_cores())

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxhoist as jh  # noqa: E402

from .throughput import split_markdown, step_split, throughput, tolerance_cli  # noqa: E402

HERE = Path(__file__).parent
P, PROFILE = jh.HoistParams.paper(), jh.TrapezoidalProfile()


def _timed(fn):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return time.perf_counter() - t0, out


def _cpu():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def peers(t_end, quick):
    from .numpy_peer import Model

    cfg = jh.SolverConfig(t_end=t_end, slack="off")
    dev = jh.DriveDeviation.paper(xi=5e-4)
    jh.simulate(P, PROFILE, dev, cfg)  # compile
    t_jax, r = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
    t_np, (tt, T, Tt) = _timed(lambda: Model(5).run(t_end=t_end))
    agree = float(np.abs(T - np.asarray(r.tension_bottom)).max() / np.abs(T).max())
    out = {
        "t_end_s": t_end,
        "steps": int(round(t_end / 1e-3)),
        "jaxhoist_s": t_jax,
        "numpy_s": t_np,
        "numpy_over_jaxhoist": t_np / t_jax,
        "agreement_rel": agree,
    }
    if not quick:
        from .ivp_peer import run_radau

        t_ivp_end = 1.0
        cfg1 = cfg.replace(t_end=t_ivp_end)
        jh.simulate(P, PROFILE, dev, cfg1)
        t_j1, r1 = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg1))
        t_ivp, (ti, Ti, nfev) = _timed(lambda: run_radau(t_end=t_ivp_end))
        out.update(
            radau_t_end_s=t_ivp_end,
            radau_s=t_ivp,
            radau_over_jaxhoist=t_ivp / t_j1,
            radau_nfev=int(nfev),
            radau_vs_newmark_max_abs_N=float(np.abs(Ti - np.asarray(r1.tension_bottom)).max()),
        )
    return out


def single_descent():
    cfg = jh.SolverConfig()
    dev = jh.DriveDeviation.paper(xi=1e-3)
    first, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
    second, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
    return {
        "steps": 112000,
        "first_call_s": first,
        "compile_s": first - second,
        "run_s": second,
        "us_per_step": 1e6 * second / 112000,
    }


def scaling(ns, t_end):
    rows = []
    dev = jh.DriveDeviation.paper(xi=1e-3)
    for n in ns:
        cfg = jh.SolverConfig(n_elements=n, t_end=t_end, record_every=10)
        first, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))  # noqa: B023 (called at once)
        run, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))  # noqa: B023 (called at once)
        rows.append({"n": n, "us_per_step": 1e6 * run / (t_end / 1e-3), "compile_s": first - run})
    base = rows[0]["us_per_step"]
    for r in rows:
        r["ratio_to_n5"] = r["us_per_step"] / base
    return rows


def batch(sizes, t_end):
    rows = []
    cfg = jh.SolverConfig(t_end=t_end, record_every=10)
    for B in sizes:
        devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.linspace(0.0, 1.5e-3, B))
        chunk = min(B, 32)  # one 64-design vmapped call stalled in XLA's CPU runtime here
        jh.sweep(P, PROFILE, devs, cfg, chunk_size=chunk)
        run, _ = _timed(lambda: jh.sweep(P, PROFILE, devs, cfg, chunk_size=chunk).tension_bottom)  # noqa: B023
        rows.append({"B": B, "s_per_design": run / B})
    for r in rows:
        r["ratio_to_B1"] = r["s_per_design"] / rows[0]["s_per_design"]
    return rows


ACC_FINE_DT = 6.25e-5  # s: the finest jaxhoist step and the reference's sampling
ACC_DTS = (2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5)
ACC_BIN = 0.01  # s: the interval of the anti-aliased (mean) series, 100 Hz
ACC_INTEGRATORS = (("newmark", 1.0), ("generalized_alpha", 0.8), ("generalized_alpha", 0.5))
ACC_TARGET_N = 10.0


def _lowpass(x, fs, cutoff=10.0):
    """Zero-phase 4th-order Butterworth low-pass [Hz] of ``x`` ``(steps, k)`` sampled at fs."""
    from scipy.signal import butter, filtfilt

    b, a = butter(4, cutoff / (0.5 * fs))
    return filtfilt(b, a, x, axis=0)


def _bin_mean(x, r):
    """Mean over consecutive groups of r samples ending at each recorded time (jaxhoist's record="mean")."""
    x = x[1:]
    return x[: (len(x) // r) * r].reshape(-1, r, *x.shape[1:]).mean(axis=1)


def accuracy(t_end, quick):
    """Bottom-tension error against a converged Radau reference (tight case, xi = 5e-4, n = 5).

    raw: max |T - T_ref| over every step (point samples). low-pass: both series box-averaged
    over the same 10 ms intervals (jaxhoist's record="mean"; the reference over the same
    discrete times), then the < 10 Hz part of the difference (zero-phase Butterworth).
    """
    from .ivp_peer import run_radau

    t_ref, (tr, T_ref, nfev) = _timed(lambda: run_radau(t_end=t_end, record_dt=ACC_FINE_DT, rtol=1e-6, atol=1e-8))
    peers = [{"name": "Radau rtol 1e-6", "s_per_sim_s": t_ref / t_end, "nfev": int(nfev)}]
    if not quick:
        t_lo, (_, T_lo, nf_lo) = _timed(lambda: run_radau(t_end=t_end, record_dt=ACC_FINE_DT, rtol=1e-4, atol=1e-6))
        err = np.abs(T_lo - T_ref)
        peers.append(
            {
                "name": "Radau rtol 1e-4",
                "s_per_sim_s": t_lo / t_end,
                "nfev": int(nf_lo),
                "raw_N": float(err.max()),
                "lowpass_N": float(
                    np.abs(_lowpass(_bin_mean(T_lo - T_ref, int(round(ACC_BIN / ACC_FINE_DT))), 1 / ACC_BIN)).max()
                ),
            }
        )
    dev = jh.DriveDeviation.paper(xi=5e-4)
    rows = []
    for integrator, rho in ACC_INTEGRATORS:
        for dt in ACC_DTS:
            stride = int(round(dt / ACC_FINE_DT))
            bins = int(round(ACC_BIN / dt))
            base = jh.SolverConfig(dt=dt, t_end=t_end, slack="off", integrator=integrator, rho_inf=rho)
            point, mean = base.replace(record_every=1), base.replace(record_every=bins, record="mean")
            jh.simulate(P, PROFILE, dev, point)
            run = min(_timed(lambda: jh.simulate(P, PROFILE, dev, point))[0] for _ in range(3))  # noqa: B023
            T = np.asarray(jh.simulate(P, PROFILE, dev, point).tension_bottom)
            Tm = np.asarray(jh.simulate(P, PROFILE, dev, mean).tension_bottom)[1:]
            ref = T_ref[::stride]
            low = _lowpass(Tm - _bin_mean(ref, bins), 1 / ACC_BIN)
            rows.append(
                {
                    "integrator": integrator,
                    "rho_inf": rho,
                    "dt": dt,
                    "s_per_sim_s": run / t_end,
                    "us_per_step": 1e6 * run / (t_end / dt),
                    "raw_N": float(np.abs(T - ref).max()),
                    "lowpass_N": float(np.abs(low).max()),
                    "aliased_N": float(np.abs(_lowpass(T[bins::bins] - ref[bins::bins], 1 / ACC_BIN)).max()),
                }
            )
    need = {}
    for integrator, rho in ACC_INTEGRATORS:
        key = integrator if integrator == "newmark" else f"{integrator} rho_inf={rho:g}"
        mine = [r for r in rows if r["integrator"] == integrator and r["rho_inf"] == rho]
        need[key] = {
            kind: max((r["dt"] for r in mine if r[kind] <= ACC_TARGET_N), default=None)
            for kind in ("raw_N", "lowpass_N")
        }
    out = {
        "t_end_s": t_end,
        "reference": "Radau rtol 1e-6 atol 1e-8",
        "reference_s": t_ref,
        "peers": peers,
        "rows": rows,
        "largest_dt_for_10N": need,
        "quick": quick,
    }
    try:
        out["plot"] = _accuracy_plot(out)
    except Exception as exc:  # the numbers matter more than the figure
        out["plot_error"] = repr(exc)
    return out


def _accuracy_plot(acc):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, kind, title in zip(axes, ("raw_N", "lowpass_N"), ("raw bottom tension", "< 10 Hz part (anti-aliased)")):
        for (integrator, rho), marker in zip(ACC_INTEGRATORS, "os^"):
            mine = [r for r in acc["rows"] if r["integrator"] == integrator and r["rho_inf"] == rho]
            label = "Newmark (avg. accel.)" if integrator == "newmark" else f"generalized-alpha rho_inf = {rho:g}"
            ax.loglog([r["s_per_sim_s"] for r in mine], [max(r[kind], 1e-3) for r in mine], marker + "-", label=label)
            for r in mine:
                ax.annotate(f"{r['dt'] * 1e3:g} ms", (r["s_per_sim_s"], max(r[kind], 1e-3)), fontsize=7)
        for peer in acc["peers"][1:]:
            ax.loglog([peer["s_per_sim_s"]], [peer[kind]], "kD", label=peer["name"])
        ax.axvline(acc["peers"][0]["s_per_sim_s"], color="k", ls=":", label="Radau rtol 1e-6 (the reference)")
        ax.axhline(ACC_TARGET_N, color="r", lw=0.8, ls="--", label="10 N target")
        ax.set_xlabel("wall time per simulated second [s]")
        ax.set_title(title)
    axes[0].set_ylabel("max error against the reference [N]")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Accuracy vs cost, tight case (xi = 5e-4, n = 5), first {acc['t_end_s']:g} s")
    fig.tight_layout()
    path = HERE / ("accuracy_quick.png" if acc["quick"] else "accuracy.png")
    fig.savefig(path, dpi=110)
    return path.name


_GRAD_SCRIPT = r"""
import json, resource, statistics, sys, time, jax, jax.numpy as jnp, jaxhoist as jh
from jaxhoist import metrics
mode, t_end = sys.argv[1], (None if sys.argv[2] == "None" else float(sys.argv[2]))
P, prof = jh.HoistParams.paper(), jh.TrapezoidalProfile()
def derivative(mode):
    # "gradient+quick": compiled with jaxhoist's options for programs that compile longer than they run
    quick, mode = mode.endswith("+quick"), mode.removesuffix("+quick")
    mode, _, checkpoint = mode.partition(":")  # "gradient:segments": reverse mode, nested checkpoints
    cfg = jh.SolverConfig(t_end=t_end, record_every=10, slack="off", checkpoint=checkpoint or "auto")
    def f(x):
        dev = jh.DriveDeviation(kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=0.0, xi=jnp.stack([0.0 * x, x]))
        return metrics.tension_imbalance(jh.simulate(P, prof, dev, cfg), smooth=True)
    # d/dx of one input: forward mode carries one tangent through the scan (no checkpoints, no
    # stored steps); reverse mode is the one for many inputs (checkpointed: the forward pass, a
    # recomputation of each record, or two with nested segments, and the backward pass).
    jit = jh.compilation.jit_quick if quick else jax.jit
    return jit({"forward": f, "jvp": jax.jacfwd(f), "gradient": jax.grad(f)}[mode])
if mode == "compare":  # every program in this one process, timed in alternation: ratios side by side
    modes = ("forward", *sys.argv[3].split(","))  # `GRAD_MODES`
    programs = {m: derivative(m).lower(1e-4).compile() for m in modes}
    for p in programs.values():
        jax.block_until_ready(p(1e-4))
    rounds = {m: [] for m in modes}
    for _ in range(5):
        for m, p in programs.items():
            t = time.perf_counter(); jax.block_until_ready(p(1e-4)); rounds[m].append(time.perf_counter() - t)
    ratios = {m: statistics.median(a / b for a, b in zip(rounds[m], rounds["forward"])) for m in modes}
    print(json.dumps({"rounds_s": rounds, "median_ratio": ratios}))
    sys.exit()
rss = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
start = rss()
compiled = derivative(mode).lower(1e-4).compile()
after_compile = rss()
jax.block_until_ready(compiled(1e-4))
t = time.perf_counter(); jax.block_until_ready(compiled(1e-4)); run = time.perf_counter() - t
temp = compiled.memory_analysis().temp_size_in_bytes / 2**20
print(json.dumps({"run_s": run, "max_rss_MB": rss(), "compile_rss_MB": after_compile - start,
                  "run_rss_MB": rss() - after_compile, "xla_temp_MB": temp}))
"""


#: The derivatives of the gradient section: (mode of `_GRAD_SCRIPT`, key prefix in the results,
#: row label, short label for the targets table). Reverse mode ("auto" checkpoints) keeps the
#: unprefixed keys; "+quick": compiled with `jaxhoist.compilation.jit_quick`.
GRAD_MODES = (
    ("jvp", "jvp_", "forward mode (`jax.jacfwd`, one tangent)", "forward mode"),
    (
        "jvp+quick",
        "jvp_quick_",
        "the same, compiled with `jaxhoist.compilation.jit_quick`",
        "the same with `jit_quick`",
    ),
    ("gradient", "", 'reverse mode (`jax.grad`, `checkpoint="auto"`: a state per record)', "reverse mode"),
    (
        "gradient+quick",
        "quick_",
        "the same, compiled with `jaxhoist.compilation.jit_quick`",
        "the same with `jit_quick`",
    ),
    (
        "gradient:segments",
        "segments_",
        'reverse mode, `checkpoint="segments"` (nested, ~2 sqrt(records) states)',
        "nested segments",
    ),
    (
        "gradient:segments+quick",
        "segments_quick_",
        "the same, compiled with `jaxhoist.compilation.jit_quick`",
        "the same with `jit_quick`",
    ),
)


def gradient(t_end):
    """Memory of each mode in a process of its own; times of all in one process, alternating."""
    out = {}
    for mode in ("forward", *(m for m, *_ in GRAD_MODES), "compare"):
        proc = subprocess.run(
            [sys.executable, "-c", _GRAD_SCRIPT, mode, str(t_end), ",".join(m for m, *_ in GRAD_MODES)],
            capture_output=True,
            text=True,
            check=True,
        )
        out[mode] = json.loads(proc.stdout.strip().splitlines()[-1])
    rounds = out["compare"]["rounds_s"]
    for mode, key, *_ in GRAD_MODES:
        out[mode]["median_s"] = (statistics.median(rounds["forward"]), statistics.median(rounds[mode]))
        out[key + "time_ratio"] = out["compare"]["median_ratio"][mode]
        out[key + "extra_rss_MB"] = out[mode]["max_rss_MB"] - out["forward"]["max_rss_MB"]
    out["t_end"] = "full descent (112 s)" if t_end is None else t_end
    return out


def _markdown(res):
    """RESULTS.md: every section that ran, the failures named, the targets of the issue last."""
    m = res["meta"]
    L = [
        "# jaxhoist benchmarks",
        "",
        f"Run {m['date']} on {m['cpu']} ({m['cores']} cores), JAX {m['jax']}, "
        f"float64, CPU. Command: `python -m benchmarks{' --quick' if m['quick'] else ''}` (each section in its own "
        "process, with a timeout). Ratios first, absolute times as context.",
        "",
    ]
    dates, here = res.get("dates", {}), f"{m['date']} on {m['cpu']}"
    if any(v != here for v in dates.values()):
        L += [
            "Sections kept from earlier runs (`--only` reruns the others), with the day and the machine they were "
            "measured on: " + "; ".join(f"{k}: {v}" for k, v in sorted(dates.items()) if v != here) + ". Compare "
            "numbers only within a section.",
            "",
        ]
    for name, render in (
        ("peers", _md_peers),
        ("single_descent", _md_single),
        ("accuracy", _md_accuracy),
        ("scaling", _md_scaling),
        ("batch", _md_batch),
        ("throughput", _md_throughput),
        ("tolerance", _md_tolerance),
        ("gradient", _md_gradient),
    ):
        sec = res.get(name)
        if sec is None:
            continue
        if isinstance(sec, dict) and "error" in sec:
            L += [f"## {name}", "", f"**Did not complete in this run**: {sec['error']}", ""]
            continue
        L += render(res, sec) + [""]
    L += _md_targets(res)
    return "\n".join(L) + "\n"


def _ok(res, name):
    sec = res.get(name)
    return sec is not None and not (isinstance(sec, dict) and "error" in sec)


def _md_peers(res, p):
    L = [
        "## Peers (same model, same dt = 1 ms, tight ropes, n = 5)",
        "",
        "| comparison | ratio | context |",
        "|---|---|---|",
        f"| NumPy per-step assembly + `numpy.linalg.solve` / jaxhoist | **{p['numpy_over_jaxhoist']:.1f}x** | "
        f"{p['t_end_s']:g} s simulated: NumPy {p['numpy_s']:.2f} s, jaxhoist {p['jaxhoist_s']:.3f} s; "
        f"agree to {p['agreement_rel']:.1e} relative |",
    ]
    if "radau_s" in p:
        L += [
            f"| `solve_ivp` Radau (rtol 1e-6, atol 1e-8) / jaxhoist | **{p['radau_over_jaxhoist']:.0f}x** | "
            f"{p['radau_t_end_s']:g} s simulated: {p['radau_s']:.1f} s, {p['radau_nfev']} RHS evaluations; "
            f"max abs(T_Radau - T_Newmark) = {p['radau_vs_newmark_max_abs_N']:.0f} N |"
        ]
    L += ["", "diffrax (optional peer of the issue) is not installed here and not a dependency; not measured."]
    return L


def _md_single(res, s):
    L = [
        "## Single descent (112 s, n = 5, dt = 1 ms, 112000 steps)",
        "",
        f"- after compilation: **{s['run_s']:.2f} s = {s['us_per_step']:.1f} us/step**; compile {s['compile_s']:.1f} s",
    ]
    if _ok(res, "peers"):
        p = res["peers"]
        L += [f"- the NumPy peer at its measured per-step cost: {s['steps'] * p['numpy_s'] / p['steps']:.0f} s"]
    return L


def _md_accuracy(res, acc):
    L = [
        f"## Accuracy per cost (tight case xi = 5e-4, n = 5, first {acc['t_end_s']:g} s)",
        "",
        f"Reference: {acc['reference']} ({acc['reference_s']:.0f} s), sampled every {ACC_FINE_DT * 1e3:g} ms. "
        "`raw`: max abs(T - T_ref) of the bottom tension over every step. `< 10 Hz`: both series averaged over the same "
        '10 ms intervals (jaxhoist `record="mean"`, the reference over the same discrete times), then the < 10 Hz '
        "part of the difference (zero-phase Butterworth). `aliased`: the same low-pass of 10 ms *point* samples, "
        "which folds the > 50 Hz element-mode error into the band. Cost: wall time per simulated second.",
        "",
        "| integrator | dt [ms] | raw [N] | < 10 Hz [N] | aliased [N] | us/step | s per simulated s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in acc["rows"]:
        name = "Newmark" if r["integrator"] == "newmark" else f"gen.-alpha rho_inf={r['rho_inf']:g}"
        L += [
            f"| {name} | {r['dt'] * 1e3:g} | {r['raw_N']:.1f} | {r['lowpass_N']:.2f} | {r['aliased_N']:.1f} | "
            f"{r['us_per_step']:.1f} | {r['s_per_sim_s']:.3f} |"
        ]
    for p in acc["peers"][1:]:
        L += [f"| {p['name']} | adaptive | {p['raw_N']:.2f} | {p['lowpass_N']:.3f} | - | - | {p['s_per_sim_s']:.1f} |"]
    L += ["", f"Largest dt meeting the {ACC_TARGET_N:g} N target (of those tried; None: none did):", ""]
    for key, v in acc["largest_dt_for_10N"].items():
        fmt = lambda d: "None" if d is None else f"{d * 1e3:g} ms"
        L += [f"- {key}: raw {fmt(v['raw_N'])}, < 10 Hz {fmt(v['lowpass_N'])}"]
    if "plot" in acc:
        L += ["", f"![accuracy vs cost]({acc['plot']})"]
    return L


def _md_scaling(res, rows):
    L = [
        "## Scaling with elements (per-step time, ratio to n = 5)",
        "",
        "| n | ratio | us/step | compile s |",
        "|---|---|---|---|",
    ]
    return L + [f"| {r['n']} | {r['ratio_to_n5']:.2f} | {r['us_per_step']:.1f} | {r['compile_s']:.1f} |" for r in rows]


def _md_batch(res, rows):
    L = [
        f"## Batch throughput (`jh.sweep`, {res['batch_t_end']:g} s simulated per design, chunks of <= 32)",
        "",
        "| B | time per design / B = 1 | s per design |",
        "|---|---|---|",
    ]
    return L + [f"| {r['B']} | {r['ratio_to_B1']:.2f} | {r['s_per_design']:.3f} |" for r in rows]


def _md_throughput(res, t):
    from .throughput import markdown

    return markdown(t)


def _md_tolerance(res, c):
    from .throughput import tolerance_markdown

    return tolerance_markdown(c)


def _md_gradient(res, g):
    """The derivative d(imbalance)/d(xi) of one input, in reverse mode (`jax.grad`, checkpointed) and,
    where measured, forward mode (`jax.jacfwd`)."""
    L = [f"## Derivative of the smooth imbalance with respect to xi ({g['t_end']})", ""]
    modes = [(label, mode, key) for mode, key, label, _ in GRAD_MODES if mode in g]
    L += [
        "Times: all the programs compiled in one process and run in turn, five rounds; the ratio is the median over "
        "the rounds of each program's time over the forward run's in the same round (medians of the times in "
        "brackets). Memory: each program in a fresh process of its own, as max RSS over the forward run's "
        "(compilation included).",
        "",
        "| mode | time / forward | peak RSS over forward | compilation RSS | the run adds | XLA buffers of the run |",
        "|---|---|---|---|---|---|",
    ]
    fwd = g["forward"]
    L += [
        f"| forward run itself | 1 ({fwd['run_s']:.1f} s) | {fwd['max_rss_MB']:.0f} MB in all | "
        f"{fwd.get('compile_rss_MB', float('nan')):.0f} MB | {fwd.get('run_rss_MB', float('nan')):.0f} MB | "
        f"{fwd.get('xla_temp_MB', float('nan')):.1f} MB |"
    ]
    for label, mode, key in modes:
        d = g[mode]
        L += [
            f"| {label} | **{g[key + 'time_ratio']:.2f}x** ({d['median_s'][1]:.1f} s vs "
            f"{d['median_s'][0]:.1f} s) | **{g[key + 'extra_rss_MB']:+.0f} MB** | "
            f"{d.get('compile_rss_MB', float('nan')):.0f} MB | {d.get('run_rss_MB', float('nan')):.0f} MB | "
            f"{d.get('xla_temp_MB', float('nan')):.1f} MB |"
        ]
    L += [
        "",
        "For a derivative with respect to one or a few inputs (drum errors, one parameter) forward mode is the one to "
        "use: one tangent rides along the scan, nothing is stored or recomputed. Reverse mode costs the same for any "
        "number of inputs, and pays for it with recomputation and a program about three times the forward's to "
        'compile (most of its memory is compilation). With `checkpoint="auto"` a run whose states fit in '
        "`jaxhoist.checkpoints.RECORD_CHECKPOINT_BYTES` (32 MiB; a full descent counts 18 MB of states, XLA keeps 14 MB) recomputes each record "
        "once; nested segments (any record count, O(sqrt(records)) states) recompute each record twice.",
    ]
    if any(mode.endswith("+quick") for _, mode, _ in modes):
        L[-1] += (
            " `jaxhoist.compilation.jit_quick` compiles with XLA's older CPU fusion emitters "
            "(`jaxhoist.compilation.QUICK_OPTIONS`): the derivatives then compile in a fraction of the memory."
        )
    return L


def _md_targets(res):
    L = ["## Against the targets of the benchmark issue", "", "| target | goal | measured |", "|---|---|---|"]
    if _ok(res, "single_descent") and _ok(res, "peers"):
        s, p = res["single_descent"], res["peers"]
        L += [
            f"| single descent after compilation | <= 0.5 s (>= 50x NumPy) | {s['run_s']:.2f} s "
            f"({s['steps'] * p['numpy_s'] / p['steps'] / s['run_s']:.0f}x NumPy) |"
        ]
    if _ok(res, "scaling"):
        rows = res["scaling"]
        L += [
            f"| t(n = {rows[-1]['n']}) / t(n = 5) | <= 20 (n = 80) | {rows[-1]['ratio_to_n5']:.1f} |",
            f"| compile time | <= 10 s | up to {max(r['compile_s'] for r in rows):.1f} s |",
        ]
    if _ok(res, "batch"):
        rows = res["batch"]
        L += [f"| batch of {rows[-1]['B']}: time per descent / single | <= 1/5 | {rows[-1]['ratio_to_B1']:.2f} |"]
    if _ok(res, "throughput"):
        t = res["throughput"]
        rows = {(r["kind"], r["B"], r.get("cores", 1)): r for r in t["rows"]}
        single = rows[("single", 1, 1)]["us_per_design_step"]
        for (kind, B), goal in ((("deviation sweep", 256), 1.0), (("parameter sweep", 64), 4.0), (("single", 1), 5.0)):
            for (kind_, B_, cores), r in rows.items():
                if (kind_, B_) != (kind, B):
                    continue
                where = "" if kind == "single" else f", B = {B}, {cores} core{'s' if cores > 1 else ''}"
                L += [
                    f"| {kind}{where} | <= {goal:g} us per design-step | "
                    f"{r['us_per_design_step']:.2f} us ({r['numpy_over_this']:.0f}x NumPy, "
                    f"{single / r['us_per_design_step']:.1f}x single) |"
                ]
        L += [
            f"| slack-heavy / tight sweep | <= 2x | {t['slack']['ratio']:.2f}x |",
            f"| compile time per configuration | <= 10 s | {min(r['compile_s'] for r in t['rows']):.0f} to "
            f"{max(r['compile_s'] for r in t['rows']):.0f} s |",
        ]
    if _ok(res, "tolerance"):
        c = res["tolerance"]
        L += [f"| `jaxhoist tolerance --samples 64` end to end | <= 30 s | {c['wall_s']:.0f} s |"]
        if "simulate_cached_s" in c:
            L += [
                f"| compile time, a configuration compiled before (`--cache-dir`) | <= 10 s | `jaxhoist simulate` "
                f"{c['simulate_cached_s']:.1f} s end to end instead of {c['simulate_s']:.1f} s; `tolerance` "
                f"{c['wall_cached_s']:.1f} s instead of {c['wall_s']:.1f} s |"
            ]
    if _ok(res, "gradient"):
        g = res["gradient"]
        measured = "; ".join(
            f"{short} {g[key + 'time_ratio']:.1f}x, {g[key + 'extra_rss_MB']:+.0f} MB"
            for mode, key, _, short in GRAD_MODES
            if mode in g
        )
        L += [f"| derivative d(imbalance)/d(xi) | <= 3x forward, <= 256 MB over forward | {measured} |"]
    return L


def _sections(q):
    steps = [
        ("peers", lambda: peers(1.0 if q else 5.0, q)),
        ("single_descent", single_descent),
        ("accuracy", lambda: accuracy(0.2 if q else 1.0, q)),
        ("scaling", lambda: scaling((5, 10) if q else (5, 10, 20, 40, 80), 0.5 if q else 2.0)),
        ("batch", lambda: batch((1, 8) if q else (1, 8, 32, 96), 0.5 if q else 2.0)),
        ("throughput", lambda: throughput(q)),
        ("tolerance", tolerance_cli),
        ("gradient", lambda: gradient(2.0 if q else None)),
    ]
    return dict(steps)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks")
    ap.add_argument("--quick", action="store_true", help="short horizons, no Radau peer (a smoke run)")
    ap.add_argument("--section", default=None, help=argparse.SUPPRESS)  # internal: run one section
    ap.add_argument(
        "--only",
        default=None,
        help="comma-separated sections to run (others keep their results from the last results.json, "
        "each with its date); default: all",
    )
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds allowed per section (default 900)")
    ap.add_argument(
        "--profile",
        action="store_true",
        help="print the split of one batched step (assembly / factorisation / solves / rest, with XLA's flop "
        "counts) of a 256-design deviation sweep and a 64-design parameter sweep (--quick: 64 and 8), then "
        "exit; writes nothing",
    )
    args = ap.parse_args(argv)
    q = args.quick
    if args.profile:
        print("\n".join(split_markdown(step_split(q))))
        return
    if args.section:  # child process: one section, JSON on stdout
        print(json.dumps(_sections(q)[args.section]()))
        return
    res = {
        "meta": {
            "date": datetime.date.today().isoformat(),
            "cpu": _cpu(),
            "cores": os.cpu_count(),
            "jax": jax.__version__,
            "quick": q,
        }
    }
    names = [n for n in _sections(q) if not (q and n in ("single_descent", "tolerance"))]
    out_json = HERE / ("results_quick.json" if q else "results.json")
    if args.only:
        wanted = [n.strip() for n in args.only.split(",")]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            ap.error(f"--only: unknown section(s) {', '.join(unknown)}; choose from {', '.join(names)}")
        names = wanted
        if out_json.exists():  # keep the other sections of the last run, each with its date
            old = json.loads(out_json.read_text())
            for key, value in old.items():
                if key not in ("meta", "dates") and key not in names:
                    res[key] = value
                    if isinstance(value, (dict, list)):
                        label = f"{old['meta']['date']} on {old['meta']['cpu']}"
                        res.setdefault("dates", {})[key] = old.get("dates", {}).get(key, label)
    for name in names:
        # Each section in a fresh process: isolates compile caches and, with a timeout, the
        # occasional stall of XLA's CPU runtime seen in long multi-compile sessions here.
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "benchmarks", "--section", name] + (["--quick"] if q else [])
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout, cwd=HERE.parent)
            res[name] = (
                json.loads(proc.stdout.strip().splitlines()[-1])
                if proc.returncode == 0
                else {"error": proc.stderr.strip().splitlines()[-1:]}
            )
        except subprocess.TimeoutExpired:
            res[name] = {"error": f"timed out after {args.timeout:.0f} s"}
        print(f"[{name}] {time.perf_counter() - t0:.1f} s: {json.dumps(res[name])[:300]}", flush=True)
    res["batch_t_end"] = 0.5 if q else 2.0
    if q:
        res["single_descent"] = {
            "steps": 112000,
            "run_s": float("nan"),
            "us_per_step": float("nan"),
            "compile_s": float("nan"),
        }
    for name in names:
        res.setdefault("dates", {})[name] = f"{res['meta']['date']} on {res['meta']['cpu']}"
    out_json.write_text(json.dumps(res, indent=2))
    (HERE / ("RESULTS_quick.md" if q else "RESULTS.md")).write_text(_markdown(res))
    print(_markdown(res))


if __name__ == "__main__":
    main()
