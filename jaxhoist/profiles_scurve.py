"""Jerk-limited (seven-phase, "S-curve") point-to-point travel."""

from __future__ import annotations

import jax.numpy as jnp

from ._pytree import Leaf, pytree_dataclass, static_field
from .motion import check_direction, check_travel, scalar_field


@pytree_dataclass
class SCurveProfile:
    """Point-to-point travel with limited speed, acceleration and jerk.

    Seven phases: jerk ``+j_max`` [m/s^3] up to ``a_max`` [m/s^2], constant acceleration, jerk
    ``-j_max`` down to ``v_max`` [m/s], cruise, and the mirror image to rest. a(t) is continuous
    and piecewise linear. Short travels give the triangular variants: the acceleration peaks
    below ``a_max`` when ``v_max`` (or the travel) is reached first, and the speed peaks below
    ``v_max`` when the travel is too short. ``direction="lower"`` runs from ``l0`` [m] down to
    ``l_max`` [m] (v >= 0), ``"hoist"`` from ``l_max`` up to ``l0`` (v <= 0). The length at
    t = 0 is `start_length`; after the end the length is held.
    Defaults: 30 m -> 1566 m, 16 m/s, 1 m/s^2, 0.5 m/s^3 (114 s).
    """

    l0: Leaf = 30.0
    l_max: Leaf = 1566.0
    v_max: Leaf = 16.0
    a_max: Leaf = 1.0
    j_max: Leaf = 0.5
    direction: str = static_field(default="lower")

    def __post_init__(self):
        check_direction(self.direction)
        for name in ("v_max", "a_max", "j_max"):
            scalar_field(self, name, "> 0", lambda x: x > 0)
        check_travel(self)

    @property
    def start_length(self) -> jnp.ndarray:
        """Rope length at t = 0 [m]: ``l0`` when lowering, ``l_max`` when hoisting."""
        return self.l0 if self.direction == "lower" else self.l_max

    @property
    def peaks(self):
        """(v_peak [m/s], a_peak [m/s^2]): the speed and acceleration actually reached."""
        dist = self.l_max - self.l0
        a, j = self.a_max, self.j_max
        dv_jerk = a * a / j  # speed gained by the two jerk phases alone when a_max is reached
        # Travel to v and back to rest without cruise: v (v/a + a/j) when a_max is reached
        # (v >= a^2/j), 2 v sqrt(v/j) otherwise. Invert it for the peak speed of a short travel.
        v_acc = 2.0 * dist * a / (dv_jerk + jnp.sqrt(dv_jerk**2 + 4.0 * dist * a))
        v_tri = jnp.cbrt(dist**2 * j / 4.0)
        v_short = jnp.where(dist >= 2.0 * a**3 / j**2, v_acc, v_tri)
        v_peak = jnp.minimum(self.v_max, v_short)
        return v_peak, jnp.minimum(a, jnp.sqrt(v_peak * j))

    @property
    def phase_durations(self):
        """(t_j, t_a, t_v) [s]: one jerk phase, the constant-acceleration phase, the cruise."""
        v_peak, a_peak = self.peaks
        t_j = a_peak / self.j_max
        t_a = jnp.maximum(v_peak / a_peak - t_j, 0.0)
        t_v = jnp.maximum((self.l_max - self.l0) / v_peak - (2.0 * t_j + t_a), 0.0)
        return t_j, t_a, t_v

    @property
    def breakpoints(self) -> jnp.ndarray:
        """Phase boundaries [s], shape ``(8,)``: 0, the six inner joints and the end."""
        t_j, t_a, t_v = self.phase_durations
        steps = jnp.stack([jnp.zeros_like(t_j), t_j, t_a, t_j, t_v, t_j, t_a, t_j])
        return jnp.cumsum(steps)

    @property
    def duration(self) -> jnp.ndarray:
        """Time at which the conveyance comes to rest [s]."""
        t_j, t_a, t_v = self.phase_durations
        return 2.0 * (2.0 * t_j + t_a) + t_v

    @property
    def jump_times(self) -> jnp.ndarray:
        """a(t) is continuous: shape ``(0,)``."""
        return jnp.zeros((0,), dtype=jnp.float64)

    def _half(self, tau):
        """Travel [m], speed [m/s], acceleration [m/s^2] at ``tau`` [s] into the acceleration phase."""
        v_peak, a_peak = self.peaks
        t_j, t_a, _ = self.phase_durations
        j = self.j_max
        t_acc = 2.0 * t_j + t_a
        tau = jnp.clip(tau, 0.0, t_acc)
        # Jerk up.
        s1, v1, a1 = j * tau**3 / 6.0, 0.5 * j * tau**2, j * tau
        # Constant acceleration from the end of the jerk-up phase.
        dt = tau - t_j
        vj = 0.5 * j * t_j**2
        s2 = j * t_j**3 / 6.0 + vj * dt + 0.5 * a_peak * dt**2
        v2 = vj + a_peak * dt
        # Jerk down, written from the end of the phase (sig = time left).
        sig = t_acc - tau
        s3 = 0.5 * v_peak * t_acc - v_peak * sig + j * sig**3 / 6.0
        v3, a3 = v_peak - 0.5 * j * sig**2, j * sig
        first, second = tau < t_j, tau < t_j + t_a
        s = jnp.where(first, s1, jnp.where(second, s2, s3))
        v = jnp.where(first, v1, jnp.where(second, v2, v3))
        acc = jnp.where(first, a1, jnp.where(second, a_peak, a3))
        return s, v, acc

    def kinematics(self, t, side: int = 0):
        """Length, velocity and acceleration at time ``t``.

        Args:
            t: time [s], scalar or array of any shape.
            side: accepted for the common interface; a(t) is continuous, so it is ignored.

        Returns:
            ``(l [m], v [m/s], a [m/s^2])``, each of the shape of ``t``.
        """
        del side
        t = jnp.asarray(t, dtype=jnp.float64)
        v_peak, _ = self.peaks
        t_j, t_a, t_v = self.phase_durations
        t_acc = 2.0 * t_j + t_a
        t_end = 2.0 * t_acc + t_v
        tc = jnp.clip(t, 0.0, t_end)
        s_up, v_up, a_up = self._half(tc)
        s_dn, v_dn, a_dn = self._half(t_end - tc)  # deceleration = time-reversed acceleration
        accel, cruise = tc < t_acc, tc < t_acc + t_v
        s_cruise = 0.5 * v_peak * t_acc + v_peak * (tc - t_acc)
        # Travel from the start, and travel still to go (exact at both ends).
        gone = jnp.where(accel, s_up, s_cruise)
        vel = jnp.where(accel, v_up, jnp.where(cruise, v_peak, v_dn))
        acc = jnp.where(accel, a_up, jnp.where(cruise, 0.0, -a_dn))
        if self.direction == "lower":
            return jnp.where(cruise, self.l0 + gone, self.l_max - s_dn), vel, acc
        return jnp.where(cruise, self.l_max - gone, self.l0 + s_dn), -vel, -acc

    def to_dict(self) -> dict:
        """Plain-JSON description: ``kind`` = ``"s-curve"`` and the constructor arguments."""
        out = {k: float(getattr(self, k)) for k in ("l0", "l_max", "v_max", "a_max", "j_max")}
        return {"kind": "s-curve", **out, "direction": self.direction}
