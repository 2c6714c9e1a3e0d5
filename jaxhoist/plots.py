"""Figures of the paper (4-8) from jaxhoist results. Matplotlib, Agg backend by default."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt
import numpy as np

from .modal import KINDS, lowest_by_kind


def profile_figure(profile, t_end=None):
    """Figure 4: l(t) [m], v(t) [m/s], a(t) [m/s^2] in three panels."""
    t_end = float(profile.duration) if t_end is None else t_end
    t = np.linspace(0.0, t_end, 2241)
    l, v, a = (np.asarray(x) for x in profile.kinematics(t))
    fig, axes = plt.subplots(3, 1, figsize=(6, 7), sharex=True)
    for ax, y, lab in zip(axes, (l, v, a), ("length l [m]", "velocity v [m/s]", "acceleration a [m/s$^2$]")):
        ax.plot(t, y, color="k")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle("Figure 4: lowering profile")
    fig.tight_layout()
    return fig


def _shade_slack(ax, t, slack):
    for i in range(slack.shape[1]):
        d = np.diff(np.concatenate([[0], slack[:, i].astype(int), [0]]))
        for s, e in zip(np.where(d == 1)[0], np.where(d == -1)[0]):
            ax.axvspan(t[s], t[min(e, len(t) - 1)], color=f"C{i}", alpha=0.15, lw=0)


def case_figure(t, res_case, xi, title=""):
    """Figures 5-7: (a) bottom tension [kN], (b) top torque [kN m], (c) conveyance accelerations."""
    T = np.asarray(res_case.tension_bottom) / 1e3
    Mt = np.asarray(res_case.torque_top) / 1e3
    acc = np.asarray(res_case.conveyance_acc)
    slack = np.asarray(res_case.slack)
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for i in range(T.shape[1]):
        axes[0].plot(t, T[:, i], lw=0.7, label=f"rope {i + 1}")
        axes[1].plot(t, Mt[:, i], lw=0.7, label=f"rope {i + 1}")
    axes[0].set_ylabel("(a) tension at conveyance [kN]")
    axes[1].set_ylabel("(b) torque at upper end [kN m]")
    for ax in axes[:2]:
        _shade_slack(ax, t, slack)
        ax.legend(loc="upper left", fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes[2]
    ax.plot(t, acc[:, 0], lw=0.6, color="k", label="longitudinal $\\ddot u_c$ (relative to a(t))")
    ax.set_ylabel("(c) longitudinal [m/s$^2$]")
    twin = ax.twinx()
    twin.plot(t, acc[:, 2], lw=0.6, color="C3", alpha=0.8, label="horizontal torsion $\\ddot\\phi_c$")
    twin.plot(t, acc[:, 1], lw=0.6, color="C2", alpha=0.8, label="vertical torsion $\\ddot\\theta_c$")
    twin.set_ylabel("rotation [rad/s$^2$]")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = twin.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)
    _shade_slack(ax, t, slack)
    axes[-1].set_xlabel("time t [s]  (shaded: slack intervals)")
    fig.suptitle(title or f"xi = {xi:g}")
    fig.tight_layout()
    return fig


def frequency_figure(track, excitation_hz, reson):
    """Figure 8: lowest natural frequencies by character and the excitation f_i(t), crossings marked."""
    fig, ax = plt.subplots(figsize=(8, 5))
    styles = {0: "-", 1: "--", 2: ":"}
    for order in range(2):
        low = lowest_by_kind(track, order)
        for kind in range(3):
            ax.plot(
                track.t,
                low[:, kind],
                styles[kind],
                color=f"C{kind}",
                lw=1.5 if order == 0 else 0.8,
                label=f"{KINDS[kind]} ({'lowest' if order == 0 else '2nd'})",
            )
    for i in range(excitation_hz.shape[1]):
        ax.plot(track.t, excitation_hz[:, i], color="k", lw=1.0, alpha=0.4 + 0.3 * i, label=f"excitation f_{i + 1}")
    for r in reson:
        ax.plot(r["time_s"], r["freq_hz"], "o", mfc="none", mec="r")
    ax.axvspan(60, 90, color="y", alpha=0.1, lw=0, label="60-90 s (paper)")
    ax.set_ylim(0, 4.5)
    ax.set_xlabel("time t [s] (frozen system at l(t))")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title("Figure 8: natural and excitation frequencies (circles: resonances)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def sweep_figure(points, values, swept):
    """Each metric against the (first) swept parameter; one line per value of a second one."""
    names = list(values)
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.3 * len(names)), sharex=True)
    x = np.asarray(points[swept[0]])
    other = np.asarray(points[swept[1]]) if len(swept) > 1 else np.zeros_like(x)
    for ax, name in zip(np.atleast_1d(axes), names):
        for val in np.unique(other):
            sel = other == val
            label = f"{swept[1]} = {val:g}" if len(swept) > 1 else None
            ax.plot(x[sel], np.asarray(values[name])[sel], "o-", ms=3, label=label)
        ax.set_ylabel(name.replace("_", " "))
        ax.grid(alpha=0.3)
        if len(swept) > 1:
            ax.legend(fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel(swept[0])
    fig.tight_layout()
    return fig


def tolerance_figure(alloc, R):
    """The allocation's optimisation history (cost and P95 imbalance against step)."""
    h = np.asarray(alloc.history)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a1.plot(h[:, 0], h[:, 1], "k.-")
    a1.set_ylabel("cost c_xi/t_xi + c_kappa/t_kappa")
    a2.plot(h[:, 0], 100 * h[:, 2], "b.-", label="P95 imbalance (design sample)")
    a2.axhline(100 * alloc.limit, color="r", ls="--", label="limit")
    a2.set_ylabel("imbalance [%]")
    a2.set_xlabel("optimiser step")
    a2.legend(fontsize=8)
    fig.suptitle(f"radius +-{1e3 * alloc.t_xi * R:.3f} mm, out-of-roundness {1e3 * alloc.t_kappa * R:.3f} mm")
    fig.tight_layout()
    return fig
