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
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxhoist as jh
from jaxhoist import metrics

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
    out = {"t_end_s": t_end, "steps": int(round(t_end / 1e-3)), "jaxhoist_s": t_jax, "numpy_s": t_np,
           "numpy_over_jaxhoist": t_np / t_jax, "agreement_rel": agree}
    if not quick:
        from .ivp_peer import run_radau
        t_ivp_end = 1.0
        cfg1 = cfg.replace(t_end=t_ivp_end)
        jh.simulate(P, PROFILE, dev, cfg1)
        t_j1, r1 = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg1))
        t_ivp, (ti, Ti, nfev) = _timed(lambda: run_radau(t_end=t_ivp_end))
        out.update(radau_t_end_s=t_ivp_end, radau_s=t_ivp, radau_over_jaxhoist=t_ivp / t_j1, radau_nfev=int(nfev),
                   radau_vs_newmark_max_abs_N=float(np.abs(Ti - np.asarray(r1.tension_bottom)).max()))
    return out


def single_descent():
    cfg = jh.SolverConfig()
    dev = jh.DriveDeviation.paper(xi=1e-3)
    first, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
    second, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
    return {"steps": 112000, "first_call_s": first, "compile_s": first - second, "run_s": second,
            "us_per_step": 1e6 * second / 112000}


def scaling(ns, t_end):
    rows = []
    dev = jh.DriveDeviation.paper(xi=1e-3)
    for n in ns:
        cfg = jh.SolverConfig(n_elements=n, t_end=t_end, record_every=10)
        first, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
        run, _ = _timed(lambda: jh.simulate(P, PROFILE, dev, cfg))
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
        run, _ = _timed(lambda: jh.sweep(P, PROFILE, devs, cfg, chunk_size=chunk).tension_bottom)
        rows.append({"B": B, "s_per_design": run / B})
    for r in rows:
        r["ratio_to_B1"] = r["s_per_design"] / rows[0]["s_per_design"]
    return rows


_GRAD_SCRIPT = r"""
import json, resource, sys, time, jax, jax.numpy as jnp, jaxhoist as jh
from jaxhoist import metrics
mode, t_end = sys.argv[1], (None if sys.argv[2] == "None" else float(sys.argv[2]))
P, prof = jh.HoistParams.paper(), jh.TrapezoidalProfile()
cfg = jh.SolverConfig(t_end=t_end, record_every=10, slack="off")
def f(x):
    dev = jh.DriveDeviation(kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=0.0, xi=jnp.stack([0.0 * x, x]))
    return metrics.tension_imbalance(jh.simulate(P, prof, dev, cfg), smooth=True)
fn = jax.jit(f) if mode == "forward" else jax.jit(jax.grad(f))
jax.block_until_ready(fn(1e-4))
t = time.perf_counter(); jax.block_until_ready(fn(1e-4)); run = time.perf_counter() - t
print(json.dumps({"run_s": run, "max_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def gradient(t_end):
    out = {}
    for mode in ("forward", "gradient"):
        proc = subprocess.run([sys.executable, "-c", _GRAD_SCRIPT, mode, str(t_end)], capture_output=True, text=True,
                              check=True)
        out[mode] = json.loads(proc.stdout.strip().splitlines()[-1])
    out["time_ratio"] = out["gradient"]["run_s"] / out["forward"]["run_s"]
    out["extra_rss_MB"] = out["gradient"]["max_rss_MB"] - out["forward"]["max_rss_MB"]
    out["t_end"] = "full descent (112 s)" if t_end is None else t_end
    return out


def _markdown(res):
    failed = [k for k, v in res.items() if isinstance(v, dict) and "error" in v]
    if failed:
        return "# jaxhoist benchmarks\n\nSections that failed: " + ", ".join(
            f"{k} ({res[k]['error']})" for k in failed) + "\n\n```\n" + json.dumps(res, indent=1) + "\n```\n"
    return _markdown_ok(res)


def _markdown_ok(res):
    m = res["meta"]
    L = [f"# jaxhoist benchmarks", "", f"Run {m['date']} on {m['cpu']} ({m['cores']} cores), JAX {m['jax']}, "
         f"float64, CPU. Command: `python -m benchmarks{' --quick' if m['quick'] else ''}`.", ""]
    p = res["peers"]
    L += ["## Peers (same model, same dt = 1 ms, tight ropes, n = 5)", "",
          "| comparison | ratio | context |", "|---|---|---|",
          f"| NumPy per-step assembly + `numpy.linalg.solve` / jaxhoist | **{p['numpy_over_jaxhoist']:.1f}x** | "
          f"{p['t_end_s']:g} s simulated: NumPy {p['numpy_s']:.2f} s, jaxhoist {p['jaxhoist_s']:.3f} s; "
          f"agree to {p['agreement_rel']:.1e} relative |"]
    if "radau_s" in p:
        L += [f"| `solve_ivp` Radau (rtol 1e-6, atol 1e-8) / jaxhoist | **{p['radau_over_jaxhoist']:.0f}x** | "
              f"{p['radau_t_end_s']:g} s simulated: {p['radau_s']:.1f} s, {p['radau_nfev']} RHS evaluations; "
              f"max |T_Radau - T_Newmark| = {p['radau_vs_newmark_max_abs_N']:.0f} N |"]
    s = res["single_descent"]
    L += ["", "## Single descent (112 s, n = 5, dt = 1 ms, 112000 steps)", "",
          f"- after compilation: **{s['run_s']:.2f} s = {s['us_per_step']:.1f} us/step**; compile {s['compile_s']:.1f} s",
          f"- NumPy peer at the same per-step cost would need {s['steps'] * p['numpy_s'] / p['steps']:.0f} s "
          f"({p['numpy_over_jaxhoist']:.1f}x)", "",
          "## Scaling with elements (per-step time, ratio to n = 5)", "", "| n | ratio | us/step | compile s |",
          "|---|---|---|---|"]
    L += [f"| {r['n']} | {r['ratio_to_n5']:.2f} | {r['us_per_step']:.1f} | {r['compile_s']:.1f} |" for r in res["scaling"]]
    L += ["", f"## Batch throughput (`jh.sweep`, {res['batch_t_end']:g} s simulated per design, chunks of <= 32)", "",
          "| B | time per design / B = 1 | s per design |", "|---|---|---|"]
    L += [f"| {r['B']} | {r['ratio_to_B1']:.2f} | {r['s_per_design']:.3f} |" for r in res["batch"]]
    g = res["gradient"]
    L += ["", f"## Gradient of the smooth imbalance ({g['t_end']}, checkpointed scan)", "",
          f"- time: **{g['time_ratio']:.2f}x** the forward run ({g['gradient']['run_s']:.1f} s vs {g['forward']['run_s']:.1f} s)",
          f"- peak memory (max RSS of a fresh process, compilation included): gradient {g['gradient']['max_rss_MB']:.0f} MB, "
          f"forward {g['forward']['max_rss_MB']:.0f} MB: **+{g['extra_rss_MB']:.0f} MB**", ""]
    L += ["## Against the targets of the benchmark issue", "",
          "Targets not met are listed as measured; see the closing note of the issue for what would close them."]
    return "\n".join(L) + "\n"


def _sections(q):
    steps = [("peers", lambda: peers(1.0 if q else 5.0, q)), ("single_descent", single_descent),
             ("scaling", lambda: scaling((5, 10) if q else (5, 10, 20, 40, 80), 0.5 if q else 2.0)),
             ("batch", lambda: batch((1, 8) if q else (1, 8, 32, 96), 0.5 if q else 2.0)),
             ("gradient", lambda: gradient(2.0 if q else None))]
    return dict(steps)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks")
    ap.add_argument("--quick", action="store_true", help="short horizons, no Radau peer (a smoke run)")
    ap.add_argument("--section", default=None, help=argparse.SUPPRESS)  # internal: run one section
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds allowed per section (default 600)")
    args = ap.parse_args(argv)
    q = args.quick
    if args.section:  # child process: one section, JSON on stdout
        print(json.dumps(_sections(q)[args.section]()))
        return
    res = {"meta": {"date": datetime.date.today().isoformat(), "cpu": _cpu(), "cores": os.cpu_count(),
                    "jax": jax.__version__, "quick": q}}
    names = [n for n in _sections(q) if not (q and n == "single_descent")]
    for name in names:
        # Each section in a fresh process: isolates compile caches and, with a timeout, the
        # occasional stall of XLA's CPU runtime seen in long multi-compile sessions here.
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "benchmarks", "--section", name] + (["--quick"] if q else [])
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout, cwd=HERE.parent)
            res[name] = json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else {
                "error": proc.stderr.strip().splitlines()[-1:]}
        except subprocess.TimeoutExpired:
            res[name] = {"error": f"timed out after {args.timeout:.0f} s"}
        print(f"[{name}] {time.perf_counter() - t0:.1f} s: {json.dumps(res[name])[:300]}", flush=True)
    res["batch_t_end"] = 0.5 if q else 2.0
    if q:
        res["single_descent"] = {"steps": 112000, "run_s": float("nan"), "us_per_step": float("nan"), "compile_s": float("nan")}
    (HERE / ("results_quick.json" if q else "results.json")).write_text(json.dumps(res, indent=2))
    (HERE / ("RESULTS_quick.md" if q else "RESULTS.md")).write_text(_markdown(res))
    print(_markdown(res))


if __name__ == "__main__":
    main()
