"""Figures of the HTML report (matplotlib, Agg backend), each returned as PNG bytes.

Every function takes a sequence of one or two `jaxhoist.report.CaseReport` and draws
one panel per case side by side (shared y axis), so two cases compare at a glance.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt
import numpy as np

DPI = 100


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _panels(cases, ylabel: str, height: float = 3.4):
    n = len(cases)
    fig, axes = plt.subplots(1, n, figsize=(9.0 if n == 1 else 12.0, height), sharey=True, squeeze=False)
    for ax, case in zip(axes[0], cases):
        ax.grid(alpha=0.3)
        ax.set_xlabel("time t [s]")
        if n > 1:
            ax.set_title(case.name, fontsize=10)
    axes[0, 0].set_ylabel(ylabel)
    return fig, axes[0]


def _shade_slack(ax, t, slack):
    """Shade each slack episode of each rope (rope colour)."""
    for i in range(slack.shape[1]):
        d = np.diff(np.concatenate([[0], slack[:, i].astype(int), [0]]))
        for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            ax.axvspan(t[s], t[min(e, len(t) - 1)], color=f"C{i}", alpha=0.2, lw=0)


def _settle(ax, case):
    if case.settle > 0:
        ax.axvspan(float(case.res.t[0]), case.settle, color="0.85", alpha=0.5, lw=0)


def tensions(cases, limit: float) -> bytes:
    """Bottom tensions [kN] with the mean +- ``limit`` band; slack intervals shaded."""
    fig, axes = _panels(cases, "tension at conveyance [kN]", 3.8)
    for ax, case in zip(axes, cases):
        t, T = np.asarray(case.res.t), np.asarray(case.res.tension_bottom) / 1e3
        mean = T.mean(axis=1)
        ax.fill_between(
            t,
            mean * (1 - limit),
            mean * (1 + limit),
            color="0.6",
            alpha=0.25,
            lw=0,
            label=f"mean $\\pm$ {100 * limit:g} %",
        )
        ax.plot(t, mean, color="k", lw=0.8, ls="--", label="mean")
        for i in range(T.shape[1]):
            ax.plot(t, T[:, i], lw=0.8, color=f"C{i}", label=f"rope {i + 1}")
        _shade_slack(ax, t, np.asarray(case.res.slack))
        ax.legend(loc="best", fontsize=7, ncol=2)
    fig.tight_layout()
    return _png(fig)


def deviation(cases, limit: float) -> bytes:
    """|T_i - mean| / mean [%] of each rope over time, with the limit line; settling time greyed."""
    fig, axes = _panels(cases, "deviation from the mean [%]")
    for ax, case in zip(axes, cases):
        t, T = np.asarray(case.res.t), np.asarray(case.res.tension_bottom)
        mean = T.mean(axis=1, keepdims=True)
        dev = 100 * np.abs(T - mean) / mean
        _settle(ax, case)
        for i in range(T.shape[1]):
            ax.plot(t, dev[:, i], lw=0.8, color=f"C{i}", label=f"rope {i + 1}")
        ax.axhline(100 * limit, color="r", ls="--", lw=1.0, label=f"limit {100 * limit:g} %")
        ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return _png(fig)


def torques(cases) -> bytes:
    """Top torques [kN m] of each rope."""
    fig, axes = _panels(cases, "torque at drum [kN m]")
    for ax, case in zip(axes, cases):
        t, M = np.asarray(case.res.t), np.asarray(case.res.torque_top) / 1e3
        for i in range(M.shape[1]):
            ax.plot(t, M[:, i], lw=0.8, color=f"C{i}", label=f"rope {i + 1}")
        ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return _png(fig)


def acceleration(cases) -> bytes:
    """Absolute vertical acceleration of the conveyance and the drum's a(t) [m/s^2] (downward positive)."""
    fig, axes = _panels(cases, "acceleration [m/s$^2$] (down +)")
    for ax, case in zip(axes, cases):
        t = np.asarray(case.res.t)
        a = np.broadcast_to(np.asarray(case.profile.kinematics(case.res.t)[2]), t.shape)
        ax.plot(t, a + np.asarray(case.res.conveyance_acc)[:, 0], lw=0.7, color="C0", label="conveyance (absolute)")
        ax.plot(t, a, lw=1.0, color="k", ls="--", label="drum a(t)")
        _shade_slack(ax, t, np.asarray(case.res.slack))
        ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return _png(fig)


def frequencies(cases) -> bytes:
    """Natural frequencies of the frozen system along the travel and the drum excitation n_i |v| / (2 pi R).

    Logarithmic frequency axis: the vertical distance between two curves is their ratio, so the
    relative resonance margin reads directly off the plot.
    """
    fig, axes = _panels(cases, "frequency [Hz] (log scale)", 3.8)
    lo, hi = np.inf, 0.0
    for ax, case in zip(axes, cases):
        r = case.resonance
        for j in range(r.natural_hz_track.shape[1]):
            ax.plot(r.times, r.natural_hz_track[:, j], color="0.45", lw=0.9, label="natural" if j == 0 else None)
        dev = case.deviation.for_ropes(r.excitation_hz_track.shape[1])
        excited = (np.asarray(dev.kappa_s) > 0) & (np.asarray(dev.lobes) > 0)
        for i in np.flatnonzero(excited):
            f = np.where(r.excitation_hz_track[:, i] > 0, r.excitation_hz_track[:, i], np.nan)
            ax.plot(r.times, f, color=f"C{i}", lw=1.6, ls="--", label=f"excitation rope {i + 1}")
            if np.any(np.isfinite(f)):
                lo = min(lo, 0.2 * float(np.nanmax(f)))
        if np.isfinite(r.margin):
            ax.plot(
                [r.time],
                [r.excitation_hz],
                "o",
                mfc="none",
                mec="r",
                ms=9,
                label=f"closest: {100 * r.margin:.1f} % at {r.time:.1f} s",
            )
        lo = min(lo, 0.7 * float(np.min(r.natural_hz_track)))
        hi = max(hi, 1.4 * float(np.max(r.natural_hz_track)))
        ax.set_yscale("log")
        ax.legend(loc="upper right", fontsize=7)
    axes[0].set_ylim(lo if np.isfinite(lo) else hi / 100, hi)
    fig.tight_layout()
    return _png(fig)
