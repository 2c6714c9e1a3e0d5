"""Throughput of single runs and batch sweeps: ``python -m benchmarks --only throughput``.

Per design-step times, measured side by side in one process after compilation (the best of
the later calls of each compiled function, `_first_second`), for one ``simulate``, deviation
sweeps (designs differing only in ``DriveDeviation``: they share assembly and factorisation)
and parameter sweeps (designs differing in ``HoistParams`` leaves: per-design work,
vectorised across designs), the NumPy peer in the same run (in a process of its own,
`numpy_peer_seconds`), the split of one (batched) step from
`jaxhoist.timing.time_batched_step`, the rope factorisations side by side (block Thomas against
cyclic reduction; unrolled against looped), slack-heavy against tight sweeps over full descents;
and (a section of its own) the ``jaxhoist tolerance`` command end to end.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

import jaxhoist as jh
from jaxhoist import timing

P, PROFILE = jh.HoistParams.paper(), jh.TrapezoidalProfile()
TIGHT = (0.0, 5e-4)  # xi range of the tight designs (no rope goes slack)
SLACK_HEAVY = (1.2e-3, 2e-3)  # xi range of designs whose ropes go slack during the descent


def split_sizes(quick: bool) -> tuple[int, int]:
    """Designs of the deviation and the parameter sweep whose steps are split (`step_split`)."""
    return (64, 8) if quick else (256, 64)


def _first_second(fn, repeats: int = 3, budget_s: float = 1.0, most: int = 20):
    """``(first call [s], best later call [s])``, each blocked until ready: compile + run, then
    the best of at least ``repeats`` runs, more (up to ``most``) while they add up to less than
    ``budget_s`` (the machines are shared: a burst of load can slow a short call 3x)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best, spent, count = float("inf"), 0.0, 0
    while count < repeats or (spent < budget_s and count < most):
        t1 = time.perf_counter()
        jax.block_until_ready(fn())
        took = time.perf_counter() - t1
        best, spent, count = min(best, took), spent + took, count + 1
    return first, best


@contextlib.contextmanager
def _patched(module, name: str, value):
    """``module.name = value`` while programs are traced (module constants read at trace time)."""
    saved = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, saved)


def side_by_side(
    cfg: jh.SolverConfig,
    B: int,
    choices: dict,
    repeats: int = 5,
    deviation_batch: int = 0,
    compiles: int = 1,
    cases: list | None = None,
) -> list[dict]:
    """The same runs compiled under each of ``choices`` (label -> context manager factory active
    while the batch is laid out and traced), timed alternately in one process (best of
    ``repeats``): one ``simulate``, a parameter sweep of ``B`` designs and, with
    ``deviation_batch`` > 0, a deviation sweep of that many designs, per design-step (or
    ``cases``: ``(label, params, deviations)`` triples, "single" for one design); each batch
    laid out as `jaxhoist.sweep` lays it out (`jaxhoist.batching.share_uniform`); ``ratio`` =
    first / second choice; ``compile_s``: the time to trace and compile each choice
    (``compiles`` > 1: the best of that many, compiled alternately)."""
    from jaxhoist import batching
    from jaxhoist.driver import n_records, run_impl, split_needed

    n, split = n_records(PROFILE, cfg), split_needed(PROFILE, cfg)
    dev1 = jh.DriveDeviation.paper(xi=5e-4)
    if cases is None:
        cases = [("single", P, dev1), (f"parameter sweep B = {B}", parameters(B), dev1)]
        if deviation_batch:
            cases.append((f"deviation sweep B = {deviation_batch}", P, deviations(deviation_batch, *TIGHT)))
    rows = []
    for kind, params, devs in cases:
        progs, compile_s = {}, dict.fromkeys(choices, float("inf"))
        for _ in range(compiles):
            for name, choice in choices.items():
                with choice():
                    if kind == "single":
                        fn, inputs = (
                            jax.jit(lambda p, d: run_impl(p, PROFILE, d, cfg, n, split=split).tension_bottom),
                            (params, devs),
                        )
                    else:
                        *inputs, p_axes, d_axes, _ = batching.layout(params, devs)
                        shared = batching.parameters_shared(p_axes)
                        one = lambda p, d, s=shared: (
                            run_impl(
                                p, PROFILE, d, cfg, n, batch_axis=batching.AXIS, shared=s, split=split
                            ).tension_bottom
                        )
                        fn = jax.jit(jax.vmap(one, in_axes=(p_axes, d_axes), axis_name=batching.AXIS))
                    t0 = time.perf_counter()
                    progs[name] = (fn.lower(*inputs).compile(), tuple(inputs))
                    compile_s[name] = min(compile_s[name], time.perf_counter() - t0)
        size = 1 if kind == "single" else batching.batch_axes(params, devs)[2]
        outs = {name: c(*args) for name, (c, args) in progs.items()}
        best = dict.fromkeys(progs, float("inf"))
        for _ in range(repeats):
            for name, (c, args) in progs.items():
                t0 = time.perf_counter()
                jax.block_until_ready(c(*args))
                best[name] = min(best[name], time.perf_counter() - t0)
        us = {name: 1e6 * t / (size * n * cfg.record_every) for name, t in best.items()}
        first, second = list(choices)[:2]
        ref = outs[first]
        rows.append(
            {
                "kind": kind,
                "us_per_design_step": us,
                "ratio": us[first] / us[second],
                "max_rel_diff": float(jnp.max(jnp.abs(outs[second] - ref)) / jnp.max(jnp.abs(ref))),
                "compile_s": compile_s,
            }
        )
    return rows


def shared_leaves(cfg: jh.SolverConfig, B: int, B_dev: int, repeats: int = 5) -> list[dict]:
    """Batched leaves whose designs agree passed unbatched (`jaxhoist.batching.share_uniform`,
    as `jaxhoist.sweep` does) against every leaf batched, `side_by_side`: the parameter sweep
    of `parameters` (built with ``jax.vmap``: every leaf batched, two varied) and a deviation
    sweep whose parameters are ``B_dev`` copies of one design."""
    from jaxhoist import batching

    copies = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B_dev,) + jnp.shape(x)), P)
    cases = [
        (f"parameter sweep B = {B} (m_c, Qa varied)", parameters(B), jh.DriveDeviation.paper(xi=5e-4)),
        (f"deviation sweep B = {B_dev}, parameters batched", copies, deviations(B_dev, *TIGHT)),
    ]
    every = lambda params, devs, p_axes, d_axes, B: (params, devs, p_axes, d_axes)
    choices = {
        "uniform leaves shared": lambda: contextlib.nullcontext(),
        "every leaf batched": lambda: _patched(batching, "share_uniform", every),
    }
    return side_by_side(cfg, B, choices, repeats, cases=cases)


def factorisations(cfg: jh.SolverConfig, B: int, repeats: int = 5) -> list[dict]:
    """Block Thomas against cyclic reduction (`jaxhoist.thomas`, `jaxhoist.tridiagonal`),
    `side_by_side`."""
    from jaxhoist import kkt

    choices = {
        "cyclic reduction": lambda: _patched(kkt, "THOMAS_MAX", 0),
        "block Thomas": lambda: _patched(kkt, "THOMAS_MAX", kkt.THOMAS_MAX),
    }
    return side_by_side(cfg, B, choices, repeats)


def load_forms(cfg: jh.SolverConfig, B: int, repeats: int = 5) -> list[dict]:
    """The load F - C V - K Q in the form `jaxhoist.frames.load_form` takes (stacked element
    blocks for one run, dense blocks for a deviation sweep, the element form for a parameter
    sweep) against the element form everywhere, `side_by_side`."""
    from jaxhoist import frames

    choices = {
        "form taken": lambda: contextlib.nullcontext(),
        "element form": lambda: _patched(frames, "load_form", lambda c, ctx: "blocks"),
    }
    return side_by_side(cfg, B, choices, repeats, deviation_batch=256)


def factor_forms(cfg: jh.SolverConfig, B: int, repeats: int = 5) -> list[dict]:
    """The plans' step factorisation written out against looped (`jaxhoist.frames.unrolled_factor`),
    `side_by_side`."""
    from jaxhoist import frames

    choices = {
        "unrolled": lambda: _patched(frames, "unrolled_factor", lambda ctx: True),
        "looped": lambda: _patched(frames, "unrolled_factor", lambda ctx: False),
    }
    return side_by_side(cfg, B, choices, repeats, deviation_batch=256)


def deviations(B: int, lo: float, hi: float) -> jh.DriveDeviation:
    """``B`` paper deviations with xi evenly spaced in [lo, hi] (fields ``(B, 2)``)."""
    return jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.linspace(lo, hi, B))


def parameters(B: int) -> jh.HoistParams:
    """``B`` hoists with the conveyance mass and the ropes' Qa scaled by 0.8 .. 1.2."""
    # Built under vmap, as a user would: the constructor validates one design at a time.
    return jax.vmap(lambda s: P.replace(m_c=P.m_c * s, Qa=P.Qa * s))(jnp.linspace(0.8, 1.2, B))


def _row(kind, B, first, second, steps, cores=1):
    us = 1e6 * second / (B * steps)
    return {
        "kind": kind,
        "B": B,
        "cores": cores,
        "us_per_design_step": us,
        "design_steps_per_s": 1e6 / us,
        "compile_s": first - second,
    }


def numpy_peer_seconds(t_end: float) -> float:
    """Wall time [s] of the NumPy peer over ``t_end`` [s], in a process of its own: run in this
    one, its BLAS's idle worker threads slowed the single run timed next 1.6-2.2x (20-28
    against 12.8 us/step, 2-core CPU)."""
    code = (
        "import time; from benchmarks.numpy_peer import Model; t = time.perf_counter(); "
        f"Model(5).run(t_end={t_end!r}); print(time.perf_counter() - t)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=Path(__file__).parent.parent
    )
    return float(proc.stdout.strip().splitlines()[-1])


def throughput(quick: bool) -> dict:
    """All throughput measurements (a JSON-able dict)."""
    # Long enough that the fixed cost of a call (validation, the initial state) is small.
    t_end = 0.1 if quick else 2.0
    cfg = jh.SolverConfig(t_end=t_end, record_every=10)
    steps = round(t_end / cfg.dt)
    dev1 = jh.DriveDeviation.paper(xi=5e-4)
    out: dict = {"t_end_s": t_end, "steps": steps, "n_elements": cfg.n_elements, "dt_s": cfg.dt}
    out["load_average"] = [os.getloadavg()[0]]  # of the machine (1 min), here and at the end
    out["numpy_us_per_step"] = 1e6 * numpy_peer_seconds(t_end) / steps

    # One device, and (where the process has one CPU device per core, as python -m benchmarks
    # and the command line set up) every core: sweeps shard their designs over the devices.
    one, cores = jax.devices()[:1], len(jax.devices())
    rows = [_row("single", 1, *_first_second(lambda: jh.simulate(P, PROFILE, dev1, cfg).tension_bottom), steps)]
    cases = [("deviation sweep", B, P, deviations(B, *TIGHT)) for B in ((1, 8, 64) if quick else (1, 8, 64, 256, 1024))]
    cases += [("parameter sweep", B, parameters(B), dev1) for B in ((8,) if quick else (8, 64))]
    for kind, B, params, devs in cases:
        for devices in (one, None) if cores > 1 and B >= 8 else (one,):
            run = lambda: jh.sweep(params, PROFILE, devs, cfg, devices=devices, chunk_size=B).tension_bottom  # noqa: B023
            rows.append(_row(kind, B, *_first_second(run), steps, cores=1 if devices else cores))
    for r in rows:
        r["numpy_over_this"] = out["numpy_us_per_step"] / r["us_per_design_step"]
        r["full_descents_per_min"] = 60.0 / (r["us_per_design_step"] * 1e-6 * 112_000)
    out["rows"] = rows

    # The split of one batched step: a deviation batch and a parameter batch (the split of one
    # design's step: `jaxhoist simulate --timing`).
    split_cfg = jh.SolverConfig(t_end=t_end, record_every=10)
    B_par = split_sizes(quick)[1]
    out["split"] = step_split(quick)
    # Where the rows ran: the process's default backend (a GPU only with a GPU build of jaxlib).
    kinds = [d.platform if d.device_kind == d.platform else f"{d.platform} ({d.device_kind})" for d in jax.devices()]
    out["devices"] = [f"{kinds.count(k)} x {k}" for k in sorted(set(kinds))]

    out["factorisation"] = factorisations(split_cfg, B_par)
    out["load_form"] = load_forms(split_cfg, B_par)
    out["factor_form"] = factor_forms(split_cfg, B_par)
    out["shared_leaves"] = shared_leaves(split_cfg, B_par, split_sizes(quick)[0], repeats=3)

    # Slack-heavy against tight designs over full descents (one compiled program: same shapes).
    B = 4 if quick else 16
    full = jh.SolverConfig(t_end=20.0 if quick else None, record_every=100)
    full_steps = round((full.t_end or 112.0) / full.dt)
    sweeps = {}
    for name, lo_hi in (("tight", TIGHT), ("slack-heavy", SLACK_HEAVY)):
        devs = deviations(B, *lo_hi)
        run = lambda: jh.sweep(P, PROFILE, devs, full, devices=one, chunk_size=B)  # noqa: B023 (called at once)
        first, second = _first_second(lambda: run().tension_bottom)  # noqa: B023
        res = run()
        sweeps[name] = {
            "us_per_design_step": 1e6 * second / (B * full_steps),
            "designs_with_slack": int(jnp.any(res.slack, axis=(1, 2)).sum()),
        }
    out["slack"] = {
        "B": B,
        "t_end_s": full.t_end or 112.0,
        **sweeps,
        "ratio": sweeps["slack-heavy"]["us_per_design_step"] / sweeps["tight"]["us_per_design_step"],
    }

    out["load_average"].append(os.getloadavg()[0])
    return out


def step_split(quick: bool) -> dict:
    """The split of one batched step (`jaxhoist.timing.time_batched_step`, 2 s runs; quick:
    0.1 s) of a deviation sweep (B = 256; quick: 64) and a parameter sweep (B = 64; quick: 8)."""
    cfg = jh.SolverConfig(t_end=0.1 if quick else 2.0, record_every=10)
    B_dev, B_par = split_sizes(quick)
    dev1 = jh.DriveDeviation.paper(xi=5e-4)
    return {
        f"deviation sweep B = {B_dev}": _split(
            timing.time_batched_step(P, PROFILE, deviations(B_dev, *TIGHT), cfg), B_dev
        ),
        f"parameter sweep B = {B_par}": _split(timing.time_batched_step(parameters(B_par), PROFILE, dev1, cfg), B_par),
    }


def split_markdown(split: dict) -> list[str]:
    """The table of `step_split` (per design-step)."""
    L = [
        "XLA's cost analysis gives the flops: of the program as written (before XLA's optimisation; "
        "GFLOP/s = those flops of a step over its measured time), and of the compiled program, whose fusions "
        "count an elementwise producer they duplicated over its whole shape (an upper estimate).",
        "",
        "| case | assemble us | factor us | solve us | rest us | step us | kflop/step as written | "
        "kflop/step compiled | GFLOP/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in split.items():
        u = s["us_per_design_step"]
        compiled = s.get("kflop_compiled_per_design_step", {}).get("step", float("nan"))
        L.append(
            f"| {name} | {u['assemble']:.2f} | {u['factor']:.2f} | {u['solve_kkt']:.2f} | {u['rest']:.2f} | "
            f"{u['step']:.2f} | {s['kflop_per_design_step']['step']:.1f}{written_note(s)} | {compiled:.1f} | "
            f"{s['gflop_per_s']:.2f} |"
        )
    return L


def written_note(split: dict) -> str:
    """The mark ``" (compiled count)"`` where the backend could not count the program as written."""
    return " (compiled count)" if split.get("kflop_source", "as written") == "compiled" else ""


def _split(t: dict, B: int) -> dict:
    """The parts of `jaxhoist.timing.time_batched_step` kept in the results."""
    return {
        "B": B,
        "us_per_design_step": {k: v / B for k, v in t["us_per_call"].items()},
        "fraction_of_step": t["fraction_of_step"],
        "kflop_per_design_step": {k: v / B for k, v in t["kflop"].items()},
        "kflop_compiled_per_design_step": {k: v / B for k, v in t["kflop_compiled"].items()},
        "kflop_source": t.get("kflop_source", "compiled"),
        "gflop_per_s": t["gflop_per_s"],
        "shared": t["shared"],
    }


def _comparison(title: str, note: list[str], rows: list[dict], ratio: str, compile_columns: bool = False) -> list[str]:
    """A markdown table of `side_by_side` rows (the two choices, their ratio, the difference)."""
    first, second = rows[0]["us_per_design_step"]
    timed = "compile_s" in rows[0] and compile_columns
    L = ["", f"### {title}", "", *note]
    head = f"| run | {first} us | {second} us | {ratio} | max rel. difference of T(l) |"
    head += f" {first} compile s | {second} compile s |" if timed else ""
    L += [head, "|---|---|---|---|---|" + ("---|---|" if timed else "")]
    for r in rows:
        u = r["us_per_design_step"]
        line = f"| {r['kind']} | {u[first]:.2f} | {u[second]:.2f} | **{r['ratio']:.2f}x** | {r['max_rel_diff']:.1e} |"
        if timed:
            line += f" {r['compile_s'][first]:.1f} | {r['compile_s'][second]:.1f} |"
        L.append(line)
    return L


def _devices_note(devices: list[str] | None) -> list[str]:
    """Where the rows ran, and the GPU column of the benchmark issue when there was no GPU."""
    if devices is None:  # results from before the devices were recorded
        return []
    note = f"Devices: {', '.join(devices)}."
    if not any(d.split(" x ")[-1].startswith(("gpu", "cuda", "rocm")) for d in devices):
        note += (
            " GPU: not measured, no GPU in this run (the GPU column of the benchmark issue, deviation sweeps "
            "of B = 1024 and 4096 and a parameter sweep of B = 256, needs a machine with one and a GPU build "
            "of jaxlib)."
        )
    return [note, ""]


def _load_note(load: list[float] | None) -> list[str]:
    """The machine's load average at the start and the end of the section, as context for the
    absolute times (ratios measured side by side are what compares)."""
    if not load:  # results from before the load was recorded
        return []
    cores = os.cpu_count() or 1
    return [
        f"Load average of the machine (1 min) at the start and the end of this section: {load[0]:.2f} and "
        f"{load[-1]:.2f} on {cores} cores (the benchmark itself keeps one or two cores busy). Absolute times on "
        "these shared machines also vary between runs at such a load: compare the ratios measured side by side.",
        "",
    ]


def markdown(t: dict) -> list[str]:
    """The RESULTS.md section of `throughput`."""
    L = [
        f"## Throughput (n = {t['n_elements']}, dt = {1e3 * t['dt_s']:g} ms, tight case, "
        f"{t['t_end_s']:g} s simulated per design, after compilation)",
        "",
        f"NumPy peer in the same run: {t['numpy_us_per_step']:.0f} us/step. Sweeps run in one chunk "
        "(`chunk_size = B`). Deviation sweeps: designs differing in the radius error xi of drum 2; "
        "parameter sweeps: hoists whose conveyance mass m_c and ropes' axial stiffness Qa are scaled by "
        "0.8..1.2, built with `jax.vmap` (every leaf batched: the sweep runs the leaves they agree on "
        "unbatched, see below).",
        "",
        "Cores: 1 is one JAX CPU device; more is one device per core, the designs sharded over them "
        "(`jaxhoist.sweep_devices`, each device running its own share with no communication), each such "
        "row measured right after its one-device row.",
        "",
        *_devices_note(t.get("devices")),
        *_load_note(t.get("load_average")),
        "| run | B | cores | us per design-step | design-steps/s | full descents/min | NumPy peer / this | compile s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in t["rows"]:
        L.append(
            f"| {r['kind']} | {r['B']} | {r.get('cores', 1)} | {r['us_per_design_step']:.2f} | "
            f"{r['design_steps_per_s']:.3g} | {r['full_descents_per_min']:.1f} | {r['numpy_over_this']:.0f}x | "
            f"{r['compile_s']:.1f} |"
        )
    L += [
        "",
        "### Split of one step (`jaxhoist.timing.time_batched_step`, per design-step; alone: "
        "`python -m benchmarks --profile`)",
        "",
        *split_markdown(t["split"]),
    ]
    if "factorisation" in t:
        L += _comparison(
            "Block Thomas against cyclic reduction (the rope factorisation, same runs side by side)",
            [],
            t["factorisation"],
            "ratio",
        )
    if "load_form" in t:
        note = [
            "`jaxhoist.frames.load_form` takes the stacked element blocks of [C | K] for one run, the "
            "dense blocks for designs sharing their parameters (a deviation sweep) and the element form "
            "(`C @ V + K @ Q` on the element matrices) for a parameter sweep, whose row compares the "
            "element form with itself (the noise of the measurement).",
            "",
        ]
        L += _comparison(
            "The load in the form taken against the element form (same runs side by side)",
            note,
            t["load_form"],
            "taken / element",
        )
    if "factor_form" in t:
        note = [
            "`jaxhoist.frames.unrolled_factor` writes the plans' elimination out only where each design "
            "of a batch owns its factor (a parameter sweep); every other factorisation (single runs, "
            "shared factors, the initial state, restarts) is a loop over the pivots. Compile s: trace "
            "and compile of each program, in a warm process.",
            "",
        ]
        L += _comparison(
            "The plans' factorisation unrolled against looped (same runs side by side)",
            note,
            t["factor_form"],
            "unrolled / looped",
            compile_columns=True,
        )
    if "shared_leaves" in t:
        note = [
            "`jaxhoist.sweep` passes a batched leaf whose designs all hold the same value unbatched "
            "(`jaxhoist.batching.share_uniform`): what depends on such leaves only is computed once for "
            "the batch, and designs whose parameters all agree share their matrices and factorisations. "
            "The parameter sweep is the one of the throughput table (built with `jax.vmap`, which batches "
            "every leaf; two of them varied); the deviation sweep passes the parameters as copies of one "
            "design.",
            "",
        ]
        L += _comparison(
            "Uniform leaves shared against every leaf batched (same runs side by side)",
            note,
            t["shared_leaves"],
            "shared / batched",
            compile_columns=True,
        )
    s = t["slack"]
    L += [
        "",
        f"Slack-heavy (xi {SLACK_HEAVY[0]:g}..{SLACK_HEAVY[1]:g}) against tight (xi {TIGHT[0]:g}..{TIGHT[1]:g}) "
        f"sweeps of B = {s['B']} over {s['t_end_s']:g} s: **{s['ratio']:.2f}x** per design-step "
        f"({s['slack-heavy']['us_per_design_step']:.2f} vs {s['tight']['us_per_design_step']:.2f} us).",
    ]
    return L


def _command(args: list[str], cache: Path) -> tuple[float, subprocess.CompletedProcess]:
    """Wall time [s] of ``jaxhoist ARGS --cache-dir CACHE`` in a fresh process, and the process."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "jaxhoist.cli", *args, "--cache-dir", str(cache)], capture_output=True, text=True
    )
    return time.perf_counter() - t0, proc


def tolerance_cli() -> dict:
    """``jaxhoist tolerance --limit 0.10 --samples 64`` end to end in a fresh process (verification
    included): wall time [s] and the elapsed time of its two sweeps (their progress lines),
    with an empty compilation cache (``--cache-dir``), then again with the cache it left; the
    same two runs of ``jaxhoist simulate`` (the full descent)."""
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        args = ["tolerance", "--limit", "0.10", "--samples", "64", "--out", str(Path(tmp) / "tolerance.json")]
        wall, proc = _command(args, cache)
        wall_cached, again = _command([*args, "--overwrite"], cache)
        sim = ["simulate", "--out", str(Path(tmp) / "run.npz"), "--quiet", "--overwrite"]
        sim_s, sim_proc = _command(sim, Path(tmp) / "simulate-cache")  # a cache of its own, empty
        sim_cached_s, sim_again = _command(sim, Path(tmp) / "simulate-cache")
    # "sweep: 100.0%  7/7 designs  elapsed   16.0 s": the basis runs, then the verification.
    done = [line for line in proc.stderr.replace("\r", "\n").splitlines() if "100.0%" in line and "elapsed" in line]
    codes = [p.returncode for p in (proc, again, sim_proc, sim_again)]
    return {
        "command": "jaxhoist tolerance --limit 0.10 --samples 64",
        "wall_s": wall,
        "wall_cached_s": wall_cached,
        "simulate_s": sim_s,
        "simulate_cached_s": sim_cached_s,
        "sweeps_s": [float(line.split("elapsed")[1].split()[0]) for line in done],
        "returncode": max(codes),
        "stderr_tail": [
            line
            for p in (proc, again, sim_proc, sim_again)
            if p.returncode
            for line in p.stderr.strip().splitlines()[-1:]
        ],
    }


def tolerance_markdown(c: dict) -> list[str]:
    """RESULTS.md lines of `tolerance_cli`."""
    sweeps = " and ".join(f"{s:.1f} s" for s in c["sweeps_s"])
    L = [
        "## The tolerance command",
        "",
        f"`{c['command']}` end to end (verification included): **{c['wall_s']:.0f} s** (exit {c['returncode']}); "
        f"its basis and verification sweeps took {sweeps} (one compiled program for both, compiled during "
        "the basis sweep; the sweeps on every core, `--cores`).",
    ]
    if "wall_cached_s" in c:
        L += [
            "",
            "With the compiled programs kept between processes (`--cache-dir`, JAX's persistent compilation "
            f"cache; the runs above started with it empty): the same command again **{c['wall_cached_s']:.1f} s**; "
            f"`jaxhoist simulate` of the full descent {c['simulate_s']:.1f} s with an empty cache, "
            f"**{c['simulate_cached_s']:.1f} s** the second time (fresh processes; what remains is starting Python "
            "and JAX, tracing and the runs).",
        ]
    return L
