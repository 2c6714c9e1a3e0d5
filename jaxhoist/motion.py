"""Hoisting motion l(t): the paper's trapezoidal lowering profile and a frozen length."""
from __future__ import annotations

import jax.numpy as jnp

from ._pytree import as_float, check, is_concrete, pytree_dataclass, set_field

# Shift used to take one-sided limits of the piecewise-constant acceleration at a grid
# time (s). Far below any time step, far above the round-off of t = i * dt.
_SIDE_EPS = 1e-9


@pytree_dataclass
class TrapezoidalProfile:
    """Lowering with a trapezoidal velocity (MODEL.md section 7, Figure 4).

    Accelerate at ``a_max`` [m/s^2] to ``v_max`` [m/s], cruise, decelerate to rest at
    ``l_max`` [m], starting from ``l0`` [m] at t = 0. When the travel is too short to reach
    ``v_max`` the profile is triangular. After the end the length stays at ``l_max``.
    Defaults: 30 m -> 1566 m, 16 m/s, 1 m/s^2 (112 s).
    """

    l0: jnp.ndarray = 30.0
    l_max: jnp.ndarray = 1566.0
    v_max: jnp.ndarray = 16.0
    a_max: jnp.ndarray = 1.0

    def __post_init__(self):
        for name in ("l0", "l_max", "v_max", "a_max"):
            value = as_float(getattr(self, name), name)
            if value.ndim != 0:
                raise ValueError(f"{name} has shape {tuple(value.shape)}; it must be a scalar")
            set_field(self, name, value)
            check(name, value, "> 0", lambda x: x > 0)
        check("l_max", self.l_max, f"> l0 = {float(self.l0) if is_concrete(self.l0) else 'l0'}",
              lambda x: x > self.l0)

    @property
    def _times(self):
        """(t1, t2, t3): end of acceleration, start of deceleration, end of motion [s]."""
        dist = self.l_max - self.l0
        v_peak = jnp.minimum(self.v_max, jnp.sqrt(self.a_max * dist))
        t1 = v_peak / self.a_max
        t_cruise = (dist - v_peak * t1) / v_peak
        return t1, t1 + t_cruise, 2.0 * t1 + t_cruise, v_peak

    @property
    def duration(self):
        """Time at which the conveyance comes to rest at ``l_max`` [s]."""
        return self._times[2]

    @property
    def jump_times(self):
        """Times at which a(t) jumps [s], shape ``(4,)``: 0, t1, t2, t3."""
        t1, t2, t3, _ = self._times
        return jnp.stack([jnp.zeros_like(t1), t1, t2, t3])

    def kinematics(self, t, side: int = 0):
        """Length [m], velocity [m/s] and acceleration [m/s^2] at time ``t`` [s].

        ``side`` = -1 / +1 returns the left / right limit of the (piecewise constant)
        acceleration at a jump; 0 the right-continuous value.
        """
        t = jnp.asarray(t, dtype=jnp.float64)
        t1, t2, t3, vp = self._times
        a_max = self.a_max
        ta = t + side * _SIDE_EPS
        acc = jnp.where((ta >= 0) & (ta < t1), a_max,
                        jnp.where((ta >= t2) & (ta < t3), -a_max, 0.0))
        tc = jnp.clip(t, 0.0, t3)
        # Closed-form distance in each phase (continuous l and v at the joints).
        s_acc = 0.5 * a_max * jnp.minimum(tc, t1) ** 2
        s_cru = vp * jnp.clip(tc - t1, 0.0, t2 - t1)
        td = jnp.clip(tc - t2, 0.0, t3 - t2)
        s_dec = vp * td - 0.5 * a_max * td**2
        length = self.l0 + s_acc + s_cru + s_dec
        vel = jnp.where(tc < t1, a_max * tc, jnp.where(tc < t2, vp, vp - a_max * td))
        vel = jnp.where(t >= t3, 0.0, vel)
        return length, vel, acc

    def to_dict(self) -> dict:
        return {"kind": "trapezoidal", **{k: float(getattr(self, k)) for k in ("l0", "l_max", "v_max", "a_max")}}


@pytree_dataclass
class ConstantLength:
    """A frozen rope length ``length`` [m] (v = a = 0), same interface as the profile.

    ``duration`` [s] is the default simulated time (10 s).
    """

    length: jnp.ndarray = 500.0
    duration: jnp.ndarray = 10.0

    def __post_init__(self):
        for name in ("length", "duration"):
            value = as_float(getattr(self, name), name)
            if value.ndim != 0:
                raise ValueError(f"{name} has shape {tuple(value.shape)}; it must be a scalar")
            set_field(self, name, value)
            check(name, value, "> 0", lambda x: x > 0)

    @property
    def l0(self):
        return self.length

    @property
    def jump_times(self):
        return jnp.zeros((0,), dtype=jnp.float64)

    def kinematics(self, t, side: int = 0):
        t = jnp.asarray(t, dtype=jnp.float64)
        zero = jnp.zeros_like(t)
        return self.length + zero, zero, zero

    def to_dict(self) -> dict:
        return {"kind": "constant", "length": float(self.length), "duration": float(self.duration)}
