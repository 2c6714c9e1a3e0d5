"""Reproduction of the paper's Figures 4-8: the three radius-error cases and Figure 8.

`reproduce` is the one pipeline behind ``jaxhoist reproduce`` and the reproduction
notebook: it simulates the cases, tracks the modes along the descent, finds the resonances
and summarises; `figures` draws Figures 4-8 from its output.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .compilation import jit_quick
from .deviation import DriveDeviation
from .driver import advance_impl, n_records, split_needed, start_impl
from .metrics import SETTLE
from .modal import ModeTrack, resonances, track_modes
from .motion import TrapezoidalProfile
from .params import HoistParams
from .progress import COMPILING, Progress
from .result import Result, raise_if_diverged
from .solver import SolverConfig

#: Radius-error coefficients of Figures 5, 6, 7.
PAPER_XI = (0.0005, 0.001, 0.0015)


@functools.cache
def batched_calls(cfg: SolverConfig, n: int, split: bool = True):
    """Compiled start and n-record advance (of its first ``count`` records) over a leading
    deviation (case) axis.

    ``split``: see `jaxhoist.driver.advance_impl`.

    The cases are mapped sequentially with ``lax.map`` inside one compiled call (one design
    at a time, so the rare branches stay branches and the numbers equal single runs).
    """
    start = jit_quick(lambda p, pr, d: jax.lax.map(lambda di: start_impl(p, pr, di, cfg), d))
    advance = jax.jit(
        lambda p, pr, d, s, first, count: jax.lax.map(
            lambda a: advance_impl(p, pr, a[0], cfg, a[1], n, first, split=split, count=count), (d, s)
        )
    )
    return start, advance


def simulate_cases(params, profile, deviations, cfg: SolverConfig, progress: bool = True, chunks: int = 20) -> Result:
    """Run a batch of deviations (leaves with a leading case axis) in one compiled scan.

    Chunks reuse the compiled step so that a progress line can be printed between them.

    Returns:
        A `jaxhoist.Result` whose fields carry a leading case axis.

    Raises:
        FloatingPointError: When a case diverges.
    """
    n_rec = n_records(profile, cfg)
    size = max(1, math.ceil(n_rec / chunks))
    split = split_needed(profile, cfg)
    state, rec0 = batched_calls(cfg, size, split)[0](params, profile, deviations)
    n_cases = len(jax.tree_util.tree_leaves(deviations)[0])
    parts, done = [], 0
    with Progress(f"simulating {n_cases} cases", n_rec, enabled=progress) as bar:
        bar.phase(COMPILING)
        while done < n_rec:
            m = min(size, n_rec - done)
            # One compiled length for every chunk, the last one included (``count``).
            state, recs = batched_calls(cfg, size, split)[1](params, profile, deviations, state, done, m)
            jax.block_until_ready(recs)
            parts.append(jax.tree_util.tree_map(lambda x, m=m: x[:, :m], recs))
            done += m
            bar.update(done)
    recs = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=1), *parts)
    res = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[:, None], b], axis=1), rec0, recs)
    for i in range(res.t.shape[0]):
        raise_if_diverged(jax.tree_util.tree_map(lambda x, i=i: x[i], res))
    return res


def paper_cases(xis=PAPER_XI, cfg: SolverConfig | None = None, progress: bool = True):
    """Simulate the paper's cases (one per xi); returns (params, profile, deviations, cfg, result)."""
    params = HoistParams.paper()
    profile = TrapezoidalProfile()
    cfg = cfg or SolverConfig()
    devs = jax.vmap(lambda x: DriveDeviation.paper(xi=x))(jnp.asarray(xis, dtype=jnp.float64))
    return params, profile, devs, cfg, simulate_cases(params, profile, devs, cfg, progress)


class Reproduction(NamedTuple):
    """Everything `reproduce` computes: inputs, the cases' results (leading case axis),
    the mode track, the excitation frequencies ``(m, k)`` [Hz], the resonances and the summary."""

    params: HoistParams
    profile: TrapezoidalProfile
    deviations: DriveDeviation
    config: SolverConfig
    result: Result
    track: ModeTrack
    excitation_hz: np.ndarray
    resonances: list
    summary: dict


def reproduce(cfg: SolverConfig | None = None, progress: bool = True, track_points: int = 225) -> Reproduction:
    """The paper's reproduction: cases of `PAPER_XI`, modes along the descent, summary.

    Args:
        cfg: Solver configuration (default: the paper's, 1 ms, records every 10 ms).
        progress: Print a progress line.
        track_points: Times at which the frozen-system modes are computed.
    """
    params, profile, devs, cfg, res = paper_cases(cfg=cfg, progress=progress)
    track = track_modes(params, profile, np.linspace(0.0, float(profile.duration), track_points), cfg.n_elements)
    v = np.asarray(profile.kinematics(track.t)[1])
    exc = np.asarray(DriveDeviation.paper().excitation_frequencies(v, float(params.R)))
    reson = resonances(track, exc)
    summary = {
        "cases": summarize(res, PAPER_XI, reson),
        "resonances": reson,
        "config": cfg.to_dict(),
        "settling_time_s": SETTLE,
    }
    return Reproduction(params, profile, devs, cfg, res, track, exc, reson, summary)


#: Figure files of `figures`, in order (Figures 4-8).
FIGURE_FILES = (
    "fig4_profile.png",
    "fig5_xi0.0005.png",
    "fig6_xi0.001.png",
    "fig7_xi0.0015.png",
    "fig8_frequencies.png",
)


def figures(rep: Reproduction) -> dict:
    """Figures 4-8 of a `reproduce` output: ``{file name: matplotlib Figure}``."""
    from . import plots

    t = np.asarray(rep.result.t[0])
    figs = {FIGURE_FILES[0]: plots.profile_figure(rep.profile)}
    for c, (xi, name) in enumerate(zip(PAPER_XI, FIGURE_FILES[1:4], strict=True)):
        case = jax.tree_util.tree_map(lambda x, c=c: x[c], rep.result)
        figs[name] = plots.case_figure(t, case, xi, title=f"Figure {5 + c}: xi = {xi:g}")
    figs[FIGURE_FILES[4]] = plots.frequency_figure(rep.track, rep.excitation_hz, rep.resonances)
    return figs


def slack_intervals(t, slack):
    """``[(start, end), ...]`` [s] of each slack episode of one rope (``t``, ``slack`` ``(steps,)``)."""
    d = np.diff(np.concatenate([[0], np.asarray(slack).astype(int), [0]]))
    starts, ends = np.where(d == 1)[0], np.where(d == -1)[0] - 1
    return [(round(float(t[a]), 6), round(float(t[b]), 6)) for a, b in zip(starts, ends)]


def claims(res: Result, summary: list) -> dict:
    """The paper's claims on Figures 5-7 (docs/model.md, "The paper's claims"), each True/False, for the three
    cases of `PAPER_XI` (``res`` batched ``(3, steps, ...)``, ``summary`` from `summarize`)."""
    s05, s10, s15 = summary
    t = np.asarray(res.t[0])
    rising = []
    for c in range(3):
        Mt = np.asarray(res.torque_top[c])[t > 20.0]
        rising += [Mt[-1, i] > 1.3 * Mt[: len(Mt) // 10, i].mean() for i in range(Mt.shape[1])]
    diffs = [c["peak_tension_difference_N"] for c in summary]
    return {
        "xi = 0.0005 keeps both ropes tight": max(s05["slack_fraction"]) == 0.0,
        "xi = 0.001: rope 2 tension intermittent (reaches zero)": s10["slack_episodes"][1] >= 1,
        "xi = 0.001: rope 2 near zero for long stretches (slack > 20 % of the time)": s10["slack_fraction"][1] > 0.2,
        "xi = 0.0015 slackens rope 2": s15["slack_fraction"][1] > 0.1,
        "xi = 0.0015: rope 1 peaks above 200 kN": s15["tension_bottom_max_N"][0] > 200e3,
        "tension difference grows with xi": bool(diffs[0] < diffs[1] < diffs[2]),
        "top torques of both ropes keep rising with l": bool(all(rising)),
    }


def summarize(res: Result, xis, reson) -> list:
    """Per-case summary dictionaries (SI units; see ``jaxhoist reproduce``)."""
    out = []
    for c, xi in enumerate(xis):
        t = np.asarray(res.t[c])
        T = np.asarray(res.tension_bottom[c])
        late = t >= SETTLE
        slack = np.asarray(res.slack[c])
        Mt = np.asarray(res.torque_top[c])
        intervals = [slack_intervals(t, slack[:, i]) for i in range(slack.shape[1])]
        out.append(
            {
                "xi": float(xi),
                "tension_bottom_min_N": T[late].min(axis=0).tolist(),
                "tension_bottom_max_N": T[late].max(axis=0).tolist(),
                "peak_tension_difference_N": float(np.abs(T[late, 0] - T[late, 1]).max()),
                "slack_fraction": slack.mean(axis=0).tolist(),
                "slack_intervals_s": intervals,
                "slack_episodes": [len(x) for x in intervals],
                "torque_top_start_Nm": Mt[0].tolist(),
                "torque_top_end_Nm": Mt[-1].tolist(),
                "resonance_times_s": [r["time_s"] for r in reson],
            }
        )
    return out
