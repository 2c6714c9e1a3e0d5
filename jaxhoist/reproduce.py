"""Reproduction of the paper's Figures 4-8: the three radius-error cases and Figure 8."""
from __future__ import annotations

import functools
import math
import sys
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .deviation import DriveDeviation
from .frequencies import modes
from .motion import TrapezoidalProfile
from .params import HoistParams
from .simulate import Result, SolverConfig, _advance_impl, _check_finite, _start_impl, n_records

#: Radius-error coefficients of Figures 5, 6, 7.
PAPER_XI = (0.0005, 0.001, 0.0015)
#: Settling time excluded from tension extrema [s].
SETTLE = 5.0



@functools.lru_cache(maxsize=None)
def _batched(cfg: SolverConfig, n: int):
    """Compiled start and n-record advance over a leading deviation (case) axis.

    The cases are mapped with ``lax.map`` inside one compiled call rather than ``vmap``:
    under ``vmap`` the ``lax.cond`` of the restarts and the impact law becomes a select that
    runs both branches at every step (measured about 3x slower per case).
    """
    start = jax.jit(lambda p, pr, d: jax.lax.map(lambda di: _start_impl(p, pr, di, cfg), d))
    advance = jax.jit(lambda p, pr, d, s: jax.lax.map(lambda a: _advance_impl(p, pr, a[0], cfg, a[1], n), (d, s)))
    return start, advance


def simulate_cases(params, profile, deviations, cfg: SolverConfig, progress: bool = True, chunks: int = 20) -> Result:
    """Run a batch of deviations (leaves with a leading case axis) in one vmapped, jitted scan.

    Returns a ``Result`` whose fields carry a leading case axis. Chunks reuse the compiled
    step so that a progress line can be printed between them.
    """
    n_rec = n_records(profile, cfg)
    size = max(1, math.ceil(n_rec / chunks))
    state, rec0 = _batched(cfg, size)[0](params, profile, deviations)
    parts, done, t0 = [], 0, time.perf_counter()
    while done < n_rec:
        m = min(size, n_rec - done)
        state, recs = _batched(cfg, m)[1](params, profile, deviations, state)
        jax.block_until_ready(recs)
        parts.append(recs)
        done += m
        if progress:
            sys.stderr.write(f"\rsimulating {len(jax.tree_util.tree_leaves(deviations)[0])} cases: "
                             f"{100 * done / n_rec:5.1f}%  elapsed {time.perf_counter() - t0:6.1f} s")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    recs = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=1), *parts)
    res = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[:, None], b], axis=1), rec0, recs)
    for i in range(res.t.shape[0]):
        _check_finite(jax.tree_util.tree_map(lambda x: x[i], res))
    return res


def paper_cases(xis=PAPER_XI, cfg: SolverConfig | None = None, progress: bool = True):
    """Simulate the paper's cases (one per xi); returns (params, profile, deviations, cfg, result)."""
    params = HoistParams.paper()
    profile = TrapezoidalProfile()
    cfg = cfg or SolverConfig()
    devs = jax.vmap(lambda x: DriveDeviation.paper(xi=x))(jnp.asarray(xis, dtype=jnp.float64))
    return params, profile, devs, cfg, simulate_cases(params, profile, devs, cfg, progress)


class ModeTrack(NamedTuple):
    """Frozen-system modes along the descent: ``t`` ``(m,)`` [s], ``length`` ``(m,)`` [m],
    ``freq_hz`` ``(m, count)``, ``kind`` ``(m, count)`` in {0 longitudinal, 1 torsional,
    2 conveyance rotation}, from the kinetic-energy split of each eigenvector."""

    t: np.ndarray
    length: np.ndarray
    freq_hz: np.ndarray
    kind: np.ndarray


KINDS = ("longitudinal", "torsional", "conveyance rotation")


def mode_character(params, shapes, length, n_elements):
    """Kinetic-energy fractions (longitudinal, torsional, conveyance rotation) of each mode.

    ``shapes`` ``(D, m)``; returns ``(m, 3)``. Rope u DOFs and u_c count as longitudinal, rope
    theta DOFs as torsional, theta_c and phi_c as conveyance rotation.
    """
    from .assembly import Layout, assemble

    lay = Layout(params.n_ropes, n_elements)
    M = assemble(params, length, 0.0, 0.0, n_elements).M.dense()
    D = lay.size
    groups = np.zeros((3, D))
    for i in range(lay.k):
        groups[0, lay.u(i, np.arange(lay.nodes))] = 1
        groups[1, lay.theta(i, np.arange(lay.nodes))] = 1
    c = lay.conveyance
    groups[0, c] = 1
    groups[2, c + 1:c + 3] = 1
    g = jnp.asarray(groups)
    # Energy of each group with the group's block of M (cross terms between groups dropped).
    e = jnp.einsum("gd,dm,de,ge,em->mg", g, shapes, M, g, shapes)
    return e / jnp.sum(e, axis=1, keepdims=True)


def track_modes(params, profile, times, n_elements=5, count=12) -> ModeTrack:
    """Lowest ``count`` frozen-system frequencies and their character at each time [s]."""
    times = np.asarray(times, dtype=float)
    lengths = np.asarray(profile.kinematics(jnp.asarray(times))[0])

    def one(l):
        md = modes(params, l, n_elements)
        frac = mode_character(params, md.shapes[:, :count], l, n_elements)
        return md.freq_hz[:count], jnp.argmax(frac, axis=1)

    f, kind = jax.jit(jax.vmap(one))(jnp.asarray(lengths))
    return ModeTrack(times, lengths, np.asarray(f), np.asarray(kind))


def lowest_by_kind(track: ModeTrack, order: int = 0):
    """``(m, 3)``: the ``order``-th lowest (0: lowest) frequency of each character at each time
    (NaN where ``count`` tracked modes hold fewer of that character)."""
    out = np.full((track.t.shape[0], 3), np.nan)
    for kind in range(3):
        masked = np.sort(np.where(track.kind == kind, track.freq_hz, np.inf), axis=1)[:, order]
        out[:, kind] = np.where(np.isfinite(masked), masked, np.nan)
    return out


def resonances(track: ModeTrack, excitation_hz, orders: int = 2):
    """Times [s] where an excitation frequency crosses a tracked mode (linear interpolation).

    ``excitation_hz`` ``(m, k)``; the ``orders`` lowest modes of each character are tracked.
    Returns a list of dicts (time, excitation, mode character, order, frequency).
    """
    found = []
    for order, kind in ((o, k) for o in range(orders) for k in range(3)):
        low = lowest_by_kind(track, order)
        for i in range(excitation_hz.shape[1]):
            diff = low[:, kind] - excitation_hz[:, i]
            ok = np.isfinite(diff[:-1]) & np.isfinite(diff[1:]) & (np.sign(diff[:-1]) * np.sign(diff[1:]) < 0)
            for j in np.where(ok)[0]:
                w = diff[j] / (diff[j] - diff[j + 1])
                t = track.t[j] + w * (track.t[j + 1] - track.t[j])
                found.append({"time_s": float(t), "excitation": f"f_{i + 1}", "mode": KINDS[kind], "order": order + 1,
                              "freq_hz": float(low[j, kind] + w * (low[j + 1, kind] - low[j, kind]))})
    return sorted(found, key=lambda r: r["time_s"])


def slack_intervals(t, slack):
    """``[(start, end), ...]`` [s] of each slack episode of one rope (``t``, ``slack`` ``(steps,)``)."""
    d = np.diff(np.concatenate([[0], np.asarray(slack).astype(int), [0]]))
    starts, ends = np.where(d == 1)[0], np.where(d == -1)[0] - 1
    return [(round(float(t[a]), 6), round(float(t[b]), 6)) for a, b in zip(starts, ends)]


def claims(res: Result, summary: list) -> dict:
    """The paper's claims on Figures 5-7 (MODEL.md section 8), each True/False, for the three
    cases of :data:`PAPER_XI` (``res`` batched ``(3, steps, ...)``, ``summary`` from :func:`summarize`)."""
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
        out.append({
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
        })
    return out
