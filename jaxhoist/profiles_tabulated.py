"""A rope length given by samples (a logged trip): a C2 cubic spline through them."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ._pytree import Leaf, as_float, is_concrete, pytree_dataclass, set_field
from .motion import SIDE_EPS

MIN_SAMPLES = 4


def spline_moments(t: jnp.ndarray, y: jnp.ndarray) -> jnp.ndarray:
    """Second derivatives at the knots of the not-a-knot cubic spline through ``(t, y)``.

    The not-a-knot conditions (continuous third derivative at the second and the last but
    one knot) are eliminated into the first and last rows of the usual moment equations,
    which leaves a diagonally dominant tridiagonal system: O(N) time and memory, and
    differentiable in ``t`` and ``y``.

    Args:
        t: knots, shape ``(N,)``, strictly increasing, N >= 4.
        y: values at the knots, shape ``(N,)``.

    Returns:
        The moments S''(t_i), shape ``(N,)``, in units of y per unit t squared.
    """
    h = jnp.diff(t)
    d = jnp.diff(y) / h
    rhs = 6.0 * (d[1:] - d[:-1])
    lower, diag, upper = h[:-1], 2.0 * (h[:-1] + h[1:]), h[1:]
    h0, h1, ha, hb = h[0], h[1], h[-2], h[-1]
    # M_0 = ((h0 + h1) M_1 - h0 M_2) / h1 and M_{N-1} = ((ha + hb) M_{N-2} - hb M_{N-3}) / ha.
    diag = diag.at[0].add(h0 * (h0 + h1) / h1).at[-1].add(hb * (ha + hb) / ha)
    upper = upper.at[0].add(-(h0**2) / h1).at[-1].set(0.0)
    lower = lower.at[-1].add(-(hb**2) / ha).at[0].set(0.0)
    inner = jax.lax.linalg.tridiagonal_solve(lower, diag, upper, rhs[:, None])[:, 0]
    m_first = ((h0 + h1) * inner[0] - h0 * inner[1]) / h1
    m_last = ((ha + hb) * inner[-1] - hb * inner[-2]) / ha
    return jnp.concatenate([m_first[None], inner, m_last[None]])


def spline_eval(t: jnp.ndarray, y: jnp.ndarray, m: jnp.ndarray, x):
    """Value, first and second derivative of the cubic spline with moments ``m`` at ``x``.

    Args:
        t: knots, shape ``(N,)``.
        y: values at the knots, shape ``(N,)``.
        m: moments from `spline_moments`, shape ``(N,)``.
        x: evaluation points (any shape), extrapolated with the end pieces outside [t_0, t_N-1].

    Returns:
        ``(S, S', S'')`` at ``x``, each of the shape of ``x``.
    """
    i = jnp.clip(jnp.searchsorted(t, x, side="right") - 1, 0, t.shape[0] - 2)
    ti, hi = t[i], t[i + 1] - t[i]
    yi, mi, mj = y[i], m[i], m[i + 1]
    dx = x - ti
    b = (y[i + 1] - yi) / hi - hi * (2.0 * mi + mj) / 6.0
    c3 = (mj - mi) / (6.0 * hi)
    value = yi + dx * (b + dx * (0.5 * mi + dx * c3))
    slope = b + dx * (mi + 3.0 * c3 * dx)
    return value, slope, mi + 6.0 * c3 * dx


@jax.custom_jvp
def _tied_moments(t, y, m):
    """``m`` (the moments stored at construction), with the derivatives of ``spline_moments(t, y)``."""
    return m


@_tied_moments.defjvp
def _tied_moments_jvp(primals, tangents):
    t, y, m = primals
    dt, dy, _ = tangents
    _, dm = jax.jvp(spline_moments, (t, y), (dt, dy))
    return m, dm


def _check_samples(t: np.ndarray, l: np.ndarray) -> None:
    """Value checks of concrete samples; one-line errors naming the field and the index."""
    for name, arr in (("t", t), ("l", l)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise ValueError(f"{name}[{bad[0]}] = {arr[bad[0]]:g} is not finite; all samples must be finite")
    if t[0] != 0.0:
        raise ValueError(f"t[0] = {t[0]:g} s; the samples must start at t = 0 (shift the times)")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(
            f"t[{i}] = {t[i]:g} s is not greater than t[{i - 1}] = {t[i - 1]:g} s; t must be strictly increasing"
        )
    bad = np.flatnonzero(l <= 0)
    if bad.size:
        raise ValueError(f"l[{bad[0]}] = {l[bad[0]]:g} m is out of range; every length must be > 0")


@pytree_dataclass
class TabulatedProfile:
    """A rope length l(t) given by samples, interpolated by a not-a-knot cubic spline.

    The spline is twice continuously differentiable and reproduces cubic polynomials
    exactly, so v(t) and a(t) are continuous inside the samples. The motion ends at the last
    sample (``duration = t[-1]``); after it the last length is held with v = a = 0 (a(t) may
    jump there, and v too unless the log ends at rest). Before t = 0 the first length is held
    at rest. The spline moments are computed once, at construction; derivatives with respect
    to the samples still flow through them when the profile is built inside the transformed
    function (``jax.grad(lambda l: TabulatedProfile(t, l).kinematics(s)[0])``).

    Attributes:
        t: sample times [s], shape ``(N,)``, N >= 4, strictly increasing, ``t[0] == 0``.
        l: rope lengths [m] at the samples, shape ``(N,)``, all > 0.
    """

    t: Leaf
    l: Leaf
    moments: Leaf = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        arrays = {}
        for name in ("t", "l"):
            value = as_float(getattr(self, name), name)
            if value.ndim != 1:
                raise ValueError(f"{name} has shape {tuple(value.shape)}; it must be 1-D (one value per sample)")
            arrays[name] = value
            set_field(self, name, value)
        if arrays["t"].shape != arrays["l"].shape:
            raise ValueError(
                f"t has {arrays['t'].shape[0]} samples and l has {arrays['l'].shape[0]}; they must have equal lengths"
            )
        if arrays["t"].shape[0] < MIN_SAMPLES:
            raise ValueError(f"t has {arrays['t'].shape[0]} samples; at least {MIN_SAMPLES} are needed")
        if is_concrete((self.t, self.l)):
            _check_samples(np.asarray(self.t), np.asarray(self.l))
        set_field(self, "moments", spline_moments(self.t, self.l))

    @classmethod
    def from_csv(cls, path, l0=None) -> TabulatedProfile:
        """Read samples from a CSV file with the header ``t,l`` or ``t,v``.

        Args:
            path: the file; one sample per row after the header, times [s] from 0, strictly increasing.
            l0: length at t = 0 [m], required for a ``t,v`` file (velocity [m/s], integrated
                exactly on its own not-a-knot spline), not allowed for a ``t,l`` file.

        Returns:
            The profile through the (given or integrated) lengths.

        Raises:
            ValueError: naming the file and row of a bad header, a non-numeric or non-finite
                value, a missing column, or the bad sample.
        """
        path = Path(path)
        lines = path.read_text().splitlines()
        header = lines[0].replace(" ", "").lower() if lines else ""
        if header not in ("t,l", "t,v"):
            raise ValueError(f"{path}: row 1: header {lines[0] if lines else ''!r} must be 't,l' or 't,v'")
        rows, data = [], []
        for number, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            cells = line.split(",")
            try:
                if len(cells) != 2:
                    raise ValueError
                values = [float(c) for c in cells]
            except ValueError:
                raise ValueError(f"{path}: row {number}: {line!r} must be two numbers separated by a comma") from None
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"{path}: row {number}: {line!r} holds a value that is not finite")
            rows.append(number)
            data.append(values)
        samples = np.asarray(data, dtype=np.float64).reshape(-1, 2)
        try:
            if header == "t,l":
                if l0 is not None:
                    raise ValueError("l0 is only used with a 't,v' file; a 't,l' file gives the lengths")
                return cls(samples[:, 0], samples[:, 1])
            if l0 is None:
                raise ValueError("l0 (length at t = 0 [m]) is required to integrate a 't,v' file")
            return cls(samples[:, 0], integrate_velocity(samples[:, 0], samples[:, 1], l0))
        except ValueError as exc:
            raise ValueError(f"{path}: {_with_row(str(exc), rows)}") from None

    @property
    def l0(self) -> jnp.ndarray:
        """Rope length at t = 0 [m] (the first sample)."""
        return self.l[0]

    @property
    def start_length(self) -> jnp.ndarray:
        """Rope length at t = 0 [m] (the first sample)."""
        return self.l[0]

    @property
    def duration(self) -> jnp.ndarray:
        """The last sample time [s]."""
        return self.t[-1]

    @property
    def jump_times(self) -> np.ndarray | jnp.ndarray:
        """Shape ``(2,)``: the start (from rest) and the end of the samples [s], where a(t) may
        jump (NumPy when the samples are concrete: no dispatch per operation)."""
        xp = np if is_concrete(self.t) else jnp
        t = xp.asarray(self.t)
        return xp.stack([t[0], t[-1]])

    def kinematics(self, t, side: int = 0):
        """Length, velocity and acceleration at time ``t``.

        Args:
            t: time [s], scalar or array of any shape.
            side: -1 / +1 for the left / right limit of a(t) at t = 0 or the last sample;
                0 for the right-continuous value (a(t) is continuous elsewhere).

        Returns:
            ``(l [m], v [m/s], a [m/s^2])``, each of the shape of ``t``.
        """
        t = jnp.asarray(t, dtype=jnp.float64)
        t_end = self.t[-1]
        moments = _tied_moments(self.t, self.l, self.moments)
        length, vel, acc = spline_eval(self.t, self.l, moments, jnp.clip(t, self.t[0], t_end))
        ta = t + side * SIDE_EPS
        vel = jnp.where((ta >= self.t[0]) & (ta < t_end), vel, 0.0)  # one-sided at the ends too
        acc = jnp.where((ta >= self.t[0]) & (ta < t_end), acc, 0.0)
        return length, vel, acc

    def to_dict(self) -> dict:
        """Plain-JSON description: ``kind`` = ``"tabulated"``, ``t`` and ``l`` as lists."""
        return {"kind": "tabulated", "t": np.asarray(self.t).tolist(), "l": np.asarray(self.l).tolist()}


def integrate_velocity(t, v, l0) -> np.ndarray:
    """Lengths [m] at the samples from velocity samples, integrating their not-a-knot spline exactly.

    Attributes:
        t: sample times [s], shape ``(N,)``, strictly increasing from 0, N >= 4.
        v: velocities [m/s] at the samples, shape ``(N,)``.
        l0: length at t = 0 [m], > 0.

    Returns:
        Lengths l(t_i) [m], shape ``(N,)``.
    """
    t, v = np.asarray(t, dtype=np.float64), np.asarray(v, dtype=np.float64)
    l0 = float(as_float(l0, "l0"))
    if not (math.isfinite(l0) and l0 > 0):
        raise ValueError(f"l0 = {l0:g} is out of range; it must be > 0")
    if t.ndim != 1 or t.shape != v.shape or t.shape[0] < MIN_SAMPLES:
        raise ValueError(
            f"t and v have shapes {t.shape} and {v.shape}; they must be 1-D with equal lengths >= {MIN_SAMPLES}"
        )
    _check_samples(t, np.full_like(t, l0))
    m = np.asarray(spline_moments(jnp.asarray(t), jnp.asarray(v)))
    h = np.diff(t)
    pieces = 0.5 * h * (v[:-1] + v[1:]) - h**3 * (m[:-1] + m[1:]) / 24.0
    return l0 + np.concatenate([[0.0], np.cumsum(pieces)])


def _with_row(message: str, rows: list) -> str:
    """Prefix an error naming sample ``[i]`` with its file row."""
    for name in ("t", "l"):
        key = f"{name}["
        if message.startswith(key):
            i = int(message[len(key) : message.index("]")])
            if i < len(rows):
                return f"row {rows[i]}: {message}"
    return message
