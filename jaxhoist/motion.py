"""Hoisting motion l(t): the profile interface, the trapezoidal profile and a frozen length.

Every profile is a frozen-dataclass JAX pytree with

- ``kinematics(t, side=0) -> (l [m], v [m/s], a [m/s^2])`` for scalar or array ``t`` [s];
  ``side`` = -1 / +1 gives the left / right limit of a(t) at a jump, 0 the right-continuous value;
- ``jump_times``: 1-D array [s] (static length per class) of the times where a(t) may jump;
- ``duration`` [s]: the end of the motion (the default simulated time);
- ``start_length`` [m]: the rope length at t = 0;
- ``to_dict()``: a plain-JSON dictionary with a ``"kind"`` key, read back by `profile_from_dict`.

The other profiles live in `jaxhoist.profiles_scurve`, `jaxhoist.profiles_tabulated`
and `jaxhoist.emergency`.
"""

from __future__ import annotations

import dataclasses
import inspect

import jax.numpy as jnp
import numpy as np

from ._pytree import Leaf, as_float, check, is_concrete, pytree_dataclass, set_field, static_field

# Shift used to take one-sided limits of a piecewise acceleration at a grid time (s).
# Far below any time step, far above the round-off of t = i * dt.
SIDE_EPS = 1e-9

DIRECTIONS = ("lower", "hoist")
PROFILE_ATTRIBUTES = ("kinematics", "jump_times", "duration", "start_length", "to_dict")


def scalar_field(obj, name: str, rule: str, ok) -> jnp.ndarray:
    """Convert field ``name`` of ``obj`` to a float64 scalar, store it and check ``ok`` on it.

    Args:
        obj: the dataclass instance (in ``__post_init__``).
        name: field name, used in the error message.
        rule: the allowed range in words, e.g. ``"> 0"``.
        ok: predicate on the (concrete) value; skipped when the value is traced.

    Returns:
        The stored float64 scalar.
    """
    value = as_float(getattr(obj, name), name)
    if value.ndim != 0:
        raise ValueError(f"{name} has shape {tuple(value.shape)}; it must be a scalar")
    set_field(obj, name, value)
    check(name, value, rule, ok)
    return value


def check_direction(direction: str) -> None:
    """Validate a profile's travel direction.

    Args:
        direction: ``"lower"`` (the length grows, v >= 0) or ``"hoist"`` (it shrinks, v <= 0).

    Raises:
        ValueError: naming the value and the allowed ones.
    """
    if direction not in DIRECTIONS:
        allowed = ", ".join(map(repr, DIRECTIONS))
        raise ValueError(f"direction = {direction!r} is not valid; it must be one of {allowed}")


def check_travel(obj) -> None:
    """Convert and check the fields ``l0`` [m] and ``l_max`` [m] of a point-to-point profile.

    Args:
        obj: the dataclass instance (in ``__post_init__``); requires 0 < l0 < l_max.

    Raises:
        ValueError: naming the field, its value and the allowed range.
    """
    for name in ("l0", "l_max"):
        scalar_field(obj, name, "> 0", lambda x: x > 0)
    bound = f"{float(obj.l0):g}" if is_concrete(obj.l0) else "l0"
    check("l_max", obj.l_max, f"> l0 = {bound}", lambda x: x > obj.l0)


def is_profile(obj) -> bool:
    """Whether ``obj`` has the profile interface.

    Args:
        obj: any object.

    Returns:
        True when it has kinematics, jump_times, duration, start_length and to_dict.
    """
    # Looked up without evaluating them (a property such as ``jump_times`` computes arrays);
    # an object that forwards its attributes (``__getattr__``) is asked the usual way.
    missing = object()
    forwards = inspect.getattr_static(type(obj), "__getattr__", missing) is not missing

    def has(name: str) -> bool:
        return inspect.getattr_static(obj, name, missing) is not missing or (forwards and hasattr(obj, name))

    return all(has(name) for name in PROFILE_ATTRIBUTES)


@pytree_dataclass
class TrapezoidalProfile:
    """Point-to-point travel with a trapezoidal velocity (the paper's Figure 4 when lowering).

    Accelerate at ``a_max`` [m/s^2] to ``v_max`` [m/s], cruise, decelerate to rest. With
    ``direction="lower"`` the length runs from ``l0`` [m] at t = 0 down to ``l_max`` [m]
    (v >= 0); with ``direction="hoist"`` it runs from ``l_max`` up to ``l0`` (v <= 0), the
    same phases mirrored. When the travel is too short to reach ``v_max`` the profile is
    triangular. After the end the length is held. ``l0`` is always the shallow end; the
    length at t = 0 is `start_length`. Defaults: 30 m -> 1566 m, 16 m/s, 1 m/s^2 (112 s).
    """

    l0: Leaf = 30.0
    l_max: Leaf = 1566.0
    v_max: Leaf = 16.0
    a_max: Leaf = 1.0
    direction: str = static_field(default="lower")

    def __post_init__(self):
        check_direction(self.direction)
        for name in ("v_max", "a_max"):
            scalar_field(self, name, "> 0", lambda x: x > 0)
        check_travel(self)

    @property
    def start_length(self) -> jnp.ndarray:
        """Rope length at t = 0 [m]: ``l0`` when lowering, ``l_max`` when hoisting."""
        return self.l0 if self.direction == "lower" else self.l_max

    @property
    def phase_times(self):
        """(t1, t2, t3, v_peak): end of acceleration, start of deceleration, end of motion [s], peak speed [m/s]."""
        # Concrete (validation, run lengths): NumPy, the same correctly rounded arithmetic
        # without a small compilation per operation; traced: jax.numpy.
        xp = np if is_concrete(self) else jnp
        l0, l_max, v_max, a_max = (xp.asarray(x) for x in (self.l0, self.l_max, self.v_max, self.a_max))
        dist = l_max - l0
        v_peak = xp.minimum(v_max, xp.sqrt(a_max * dist))
        t1 = v_peak / a_max
        t_cruise = (dist - v_peak * t1) / v_peak
        return t1, t1 + t_cruise, 2.0 * t1 + t_cruise, v_peak

    @property
    def duration(self) -> jnp.ndarray:
        """Time at which the conveyance comes to rest [s]."""
        return self.phase_times[2]

    @property
    def jump_times(self) -> np.ndarray | jnp.ndarray:
        """Times at which a(t) jumps [s], shape ``(4,)``: 0, t1, t2, t3 (NumPy when the fields
        are concrete)."""
        t1, t2, t3, _ = self.phase_times
        xp = np if is_concrete(self) else jnp  # as `phase_times`: no dispatch per operation
        return xp.stack([xp.zeros_like(t1), t1, t2, t3])

    def kinematics(self, t, side: int = 0):
        """Length, velocity and acceleration at time ``t``.

        Args:
            t: time [s], scalar or array of any shape.
            side: -1 / +1 for the left / right limit of the (piecewise constant) acceleration
                at a jump; 0 for the right-continuous value.

        Returns:
            ``(l [m], v [m/s], a [m/s^2])``, each of the shape of ``t``.
        """
        t = jnp.asarray(t, dtype=jnp.float64)
        t1, t2, t3, vp = self.phase_times
        a_max = self.a_max
        ta = t + side * SIDE_EPS
        acc = jnp.where((ta >= 0) & (ta < t1), a_max, jnp.where((ta >= t2) & (ta < t3), -a_max, 0.0))
        tc = jnp.clip(t, 0.0, t3)
        # Closed-form distance in each phase (continuous l and v at the joints).
        s_acc = 0.5 * a_max * jnp.minimum(tc, t1) ** 2
        s_cru = vp * jnp.clip(tc - t1, 0.0, t2 - t1)
        td = jnp.clip(tc - t2, 0.0, t3 - t2)
        s_dec = vp * td - 0.5 * a_max * td**2
        vel = jnp.where(tc < t1, a_max * tc, jnp.where(tc < t2, vp, vp - a_max * td))
        vel = jnp.where(t >= t3, 0.0, vel)
        if self.direction == "lower":
            return self.l0 + s_acc + s_cru + s_dec, vel, acc
        return self.l_max - (s_acc + s_cru + s_dec), -vel, -acc

    def to_dict(self) -> dict:
        """Plain-JSON description: ``kind`` = ``"trapezoidal"`` and the constructor arguments."""
        out = {k: float(getattr(self, k)) for k in ("l0", "l_max", "v_max", "a_max")}
        return {"kind": "trapezoidal", **out, "direction": self.direction}


@pytree_dataclass
class ConstantLength:
    """A frozen rope length ``length`` [m] (v = a = 0), same interface as the profiles.

    ``duration`` [s] is the default simulated time (10 s).
    """

    length: Leaf = 500.0
    duration: Leaf = 10.0

    def __post_init__(self):
        for name in ("length", "duration"):
            scalar_field(self, name, "> 0", lambda x: x > 0)

    @property
    def l0(self) -> jnp.ndarray:
        """Rope length at t = 0 [m] (the frozen length)."""
        return self.length

    @property
    def start_length(self) -> jnp.ndarray:
        """Rope length at t = 0 [m] (the frozen length)."""
        return self.length

    @property
    def jump_times(self) -> jnp.ndarray:
        """No jumps: shape ``(0,)``."""
        return jnp.zeros((0,), dtype=jnp.float64)

    def kinematics(self, t, side: int = 0):
        """``(length [m], 0, 0)`` broadcast to the shape of ``t`` [s]; ``side`` is ignored."""
        t = jnp.asarray(t, dtype=jnp.float64)
        zero = jnp.zeros_like(t)
        return self.length + zero, zero, zero

    def to_dict(self) -> dict:
        """Plain-JSON description: ``kind`` = ``"constant"``, ``length`` and ``duration``."""
        return {"kind": "constant", "length": float(self.length), "duration": float(self.duration)}


def profile_kinds() -> dict:
    """The profile classes by their ``to_dict`` kind.

    Returns:
        ``{"trapezoidal": TrapezoidalProfile, "s-curve": SCurveProfile, "tabulated": TabulatedProfile,
        "emergency-stop": EmergencyStop, "constant": ConstantLength}``.
    """
    from .emergency import EmergencyStop
    from .profiles_scurve import SCurveProfile
    from .profiles_tabulated import TabulatedProfile

    return {
        "trapezoidal": TrapezoidalProfile,
        "s-curve": SCurveProfile,
        "tabulated": TabulatedProfile,
        "emergency-stop": EmergencyStop,
        "constant": ConstantLength,
    }


def profile_from_dict(d: dict):
    """Build a profile from the dictionary written by its ``to_dict()`` (also a TOML table).

    Args:
        d: ``{"kind": ..., <constructor arguments>}``; an ``"emergency-stop"`` holds its base
            profile's dictionary under ``"base"``.

    Returns:
        The profile (validated like its constructor).

    Raises:
        ValueError: unknown or missing kind, unknown or missing key, or a bad value.
        TypeError: ``d`` is not a dict.
    """
    if not isinstance(d, dict):
        raise TypeError(f"a profile description must be a dict, got {type(d).__name__}")
    kinds = profile_kinds()
    kind = d.get("kind")
    if kind not in kinds:
        raise ValueError(f"profile kind = {kind!r} is unknown; it must be one of {', '.join(map(repr, kinds))}")
    cls = kinds[kind]
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = [f.name for f in fields]
    body = {k: v for k, v in d.items() if k != "kind"}
    for key in body:
        if key not in names:
            raise ValueError(f"profile key {key!r} is not valid for kind {kind!r}; allowed keys: {', '.join(names)}")
    for f in fields:
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and f.name not in body:
            raise ValueError(f"profile of kind {kind!r} needs the key {f.name!r}")
    if kind == "emergency-stop" and isinstance(body["base"], dict):
        body["base"] = profile_from_dict(body["base"])
    return cls(**body)
