"""Modal analysis of the frozen system (v = a = 0): natural frequencies, mode shapes, their
character, and their track along the travel of any motion profile (Figure 8)."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import constraints as cons
from .assembly import Layout, assemble
from .equaliser import volume_compliance


class Modes(NamedTuple):
    """Undamped modes: ``freq_hz`` ``(m,)`` ascending and mode shapes ``(D, m)`` (full DOFs)."""

    freq_hz: jnp.ndarray
    shapes: jnp.ndarray


def _layout(params, n_elements: int) -> Layout:
    return Layout(params.n_ropes, n_elements, 0 if params.equaliser is None else params.n_ropes)


def _constraints_and_stiffness(params, layout: Layout, K):
    """The frozen system's exact rows and its stiffness: with an equaliser, its pistons free of
    their stops, the volume row exact (incompressible) or a spring G_v^T G_v / c_v in K."""
    G = cons.matrix(params, layout)
    if params.equaliser is None:
        return G, K
    k = params.n_ropes
    c_v = volume_compliance(params)
    if c_v is None:
        return G[: 4 * k + 1], K
    return G[: 4 * k], K + jnp.outer(G[4 * k], G[4 * k]) / c_v


def _null_space(G):
    """Orthonormal basis ``(D, D - r)`` of {Q : G Q = 0} (G has full row rank r)."""
    _, _, vh = jnp.linalg.svd(G, full_matrices=True)
    return vh[G.shape[0] :].T


@partial(jax.jit, static_argnames=("n_elements",))
def modes(params, length, n_elements: int = 5) -> Modes:
    """All undamped modes of the frozen hoist at rope length ``length`` [m], every rope tight.

    Eliminates the constraints with a null-space basis Z of G, then solves the symmetric
    generalized problem Z^T K Z y = w^2 Z^T M Z y by Cholesky reduction. With an equaliser its
    pistons are DOFs (free of their stops; undamped like everything here).
    """
    layout = _layout(params, n_elements)
    sys_ = assemble(params, length, 0.0, 0.0, n_elements)
    G, K = _constraints_and_stiffness(params, layout, sys_.K.dense())
    Z = _null_space(G)
    Mr = Z.T @ sys_.M.dense() @ Z
    Kr = Z.T @ K @ Z
    Kr = 0.5 * (Kr + Kr.T)  # exactly symmetric at v = 0; remove round-off asymmetry
    L = jnp.linalg.cholesky(Mr)
    Linv = jax.scipy.linalg.solve_triangular(L, jnp.eye(L.shape[0]), lower=True)
    w2, y = jnp.linalg.eigh(Linv @ Kr @ Linv.T)
    shapes = Z @ (Linv.T @ y)
    return Modes(jnp.sqrt(jnp.maximum(w2, 0.0)) / (2 * jnp.pi), shapes)


def natural_frequencies(params, length, n_elements: int = 5, count: int | None = None):
    """Natural frequencies [Hz], ascending, of the frozen system at ``length`` [m].

    ``count`` keeps the lowest ones (default: all ``2k(2n-1) + 3``).
    """
    if not (isinstance(n_elements, int) and n_elements >= 1):
        raise ValueError(f"n_elements = {n_elements!r} is invalid; it must be an integer >= 1")
    f = modes(params, jnp.asarray(length, dtype=jnp.float64), n_elements).freq_hz
    if count is not None:
        if not (isinstance(count, int) and 1 <= count <= f.shape[0]):
            raise ValueError(f"count = {count!r} is invalid; it must be an integer in [1, {f.shape[0]}]")
        f = f[:count]
    return f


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
    theta DOFs as torsional, theta_c and phi_c as conveyance rotation (an equaliser's pistons:
    longitudinal).
    """
    lay = _layout(params, n_elements)
    M = assemble(params, length, 0.0, 0.0, n_elements).M.dense()
    D = lay.size
    groups = np.zeros((3, D))
    for i in range(lay.k):
        groups[0, lay.u(i, np.arange(lay.nodes))] = 1
        groups[1, lay.theta(i, np.arange(lay.nodes))] = 1
    c = lay.conveyance
    groups[0, c] = 1
    groups[0, c + 3 :] = 1  # pistons
    groups[2, c + 1 : c + 3] = 1
    g = jnp.asarray(groups)
    # Energy of each group with the group's block of M (cross terms between groups dropped).
    e = jnp.einsum("gd,dm,de,ge,em->mg", g, shapes, M, g, shapes)
    return e / jnp.sum(e, axis=1, keepdims=True)


def track_modes(params, profile, times, n_elements: int = 5, count: int = 12) -> ModeTrack:
    """Lowest ``count`` frozen-system frequencies and their character at each time [s].

    Works for any motion profile: the frozen system at each time has the rope length l(t).
    """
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
                found.append(
                    {
                        "time_s": float(t),
                        "excitation": f"f_{i + 1}",
                        "mode": KINDS[kind],
                        "order": order + 1,
                        "freq_hz": float(low[j, kind] + w * (low[j + 1, kind] - low[j, kind])),
                    }
                )
    return sorted(found, key=lambda r: r["time_s"])
