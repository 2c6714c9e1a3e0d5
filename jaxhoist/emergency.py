"""Emergency stop: a profile followed until the brake acts, then a constant deceleration to rest."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from ._pytree import Leaf, is_concrete, pytree_dataclass
from .motion import SIDE_EPS, is_profile, scalar_field


@pytree_dataclass
class EmergencyStop:
    """Follow ``base`` until the brake acts, then stop at a constant deceleration and hold.

    The trip is detected at ``t_trip`` [s]; the brake acts after the dead time ``delay`` [s],
    at t_b = t_trip + delay. From there the conveyance decelerates at ``deceleration``
    [m/s^2] against its direction of travel (a = -deceleration when lowering, v > 0;
    +deceleration when hoisting, v < 0) until v = 0 at the stop time
    t_s = t_b + |v(t_b)| / deceleration, then the length is held. If v(t_b) = 0 nothing
    happens (t_s = t_b). a(t) jumps at t_b and t_s.

    Attributes:
        base: the planned motion (any profile).
        t_trip: trip time [s], >= 0; t_trip + delay must lie before ``base.duration``.
        deceleration: braking deceleration [m/s^2], > 0.
        delay: brake dead time [s], >= 0.
    """

    base: Any
    t_trip: Leaf
    deceleration: Leaf
    delay: Leaf = 0.0

    def __post_init__(self):
        if not is_profile(self.base):
            raise ValueError(
                f"base = {type(self.base).__name__} is not a motion profile; it must have "
                "kinematics, jump_times, duration, start_length and to_dict"
            )
        scalar_field(self, "t_trip", ">= 0", lambda x: x >= 0)
        scalar_field(self, "deceleration", "> 0", lambda x: x > 0)
        scalar_field(self, "delay", ">= 0", lambda x: x >= 0)
        if is_concrete((self.base, self.t_trip, self.delay)):
            with jax.ensure_compile_time_eval():
                t_end = float(self.base.duration)
            t_b = float(self.t_trip + self.delay)
            if not t_b < t_end:
                raise ValueError(
                    f"t_trip = {float(self.t_trip):g} s is out of range; t_trip + delay = {t_b:g} s "
                    f"must be < base.duration = {t_end:g} s"
                )

    @property
    def l0(self) -> jnp.ndarray:
        """Rope length at t = 0 [m] (the base's start length)."""
        return self.base.start_length

    @property
    def start_length(self) -> jnp.ndarray:
        """Rope length at t = 0 [m] (the base's start length)."""
        return self.base.start_length

    @property
    def brake_time(self) -> jnp.ndarray:
        """t_b = t_trip + delay [s], when the deceleration starts."""
        return self.t_trip + self.delay

    def _brake_state(self):
        """(t_b [s], l(t_b) [m], v(t_b) [m/s], direction sign of v(t_b), stop time [s])."""
        t_b = self.brake_time
        l_b, v_b, _ = self.base.kinematics(t_b)
        return t_b, l_b, v_b, jnp.sign(v_b), t_b + jnp.abs(v_b) / self.deceleration

    @property
    def stop_time(self) -> jnp.ndarray:
        """Time at which the conveyance is at rest [s]."""
        return self._brake_state()[4]

    @property
    def duration(self) -> jnp.ndarray:
        """The stop time [s]."""
        return self.stop_time

    @property
    def jump_times(self) -> jnp.ndarray:
        """The base's jump times before t_b (later ones replaced by t_b), then t_b and the stop time [s].

        Shape ``(len(base.jump_times) + 2,)``.
        """
        t_b, _, _, _, t_s = self._brake_state()
        base_jumps = self.base.jump_times
        return jnp.concatenate([jnp.where(base_jumps < t_b, base_jumps, t_b), jnp.stack([t_b, t_s])])

    def kinematics(self, t, side: int = 0):
        """Length, velocity and acceleration at time ``t``.

        Args:
            t: time [s], scalar or array of any shape.
            side: -1 / +1 for the left / right limit of a(t) at a jump; 0 for the
                right-continuous value. Before t_b it is passed on to the base.

        Returns:
            ``(l [m], v [m/s], a [m/s^2])``, each of the shape of ``t``.
        """
        t = jnp.asarray(t, dtype=jnp.float64)
        t_b, l_b, v_b, sign, t_s = self._brake_state()
        l_base, v_base, a_base = self.base.kinematics(t, side)
        dt = jnp.clip(t - t_b, 0.0, t_s - t_b)
        a_brake = -sign * self.deceleration
        before = t < t_b
        length = jnp.where(before, l_base, l_b + v_b * dt + 0.5 * a_brake * dt**2)
        vel = jnp.where(before, v_base, jnp.where(t < t_s, v_b + a_brake * dt, 0.0))
        ta = t + side * SIDE_EPS
        acc = jnp.where(ta < t_b, a_base, jnp.where(ta < t_s, a_brake, 0.0))
        return length, vel, acc

    def to_dict(self) -> dict:
        """Plain-JSON description: ``kind`` = ``"emergency-stop"``, the base's dictionary under ``base``."""
        return {
            "kind": "emergency-stop",
            "base": self.base.to_dict(),
            "t_trip": float(self.t_trip),
            "deceleration": float(self.deceleration),
            "delay": float(self.delay),
        }
