"""Design checks of a simulated run against user-set limits: pass/fail with a margin.

Each rule is a frozen dataclass holding its thresholds, a description and a note on where the
threshold comes from; ``rule.check(res, params, profile)`` returns a `RuleResult` (or
``None`` when the rule does not apply to the run, e.g. the brake band outside an emergency stop).
The defaults are common practice or plain user choices, not the values of any particular code:
set the thresholds your project's regulations require.

Margin convention: ``margin > 0`` passes, ``margin <= 0`` fails; it is the distance from the
value to the limit relative to the limit, on the safe side:
``(limit - value) / limit`` for an upper limit, ``(value - limit) / limit`` for a lower limit.
The slack rule, whose limit is a fraction of the static share that may be 0, uses
``value - limit`` (both already relative to the static share).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from . import metrics
from .metrics import SETTLE

if TYPE_CHECKING:  # annotations only
    from .params import HoistParams
    from .result import Result


@dataclasses.dataclass(frozen=True)
class RuleResult:
    """Outcome of one rule on one run.

    Attributes:
        name: the rule's name.
        passed: whether the run satisfies the rule.
        value: the checked quantity (in ``unit``); None if it could not be evaluated.
        limit: the threshold it is compared with (in ``unit``).
        margin: relative distance to the limit, > 0 passes (see the module docstring).
        time: when the value (the worst sample) occurs [s]; None if not applicable.
        unit: unit of ``value`` and ``limit`` ("-" for ratios).
        detail: a short explanation (which rope, how often, ...).
    """

    name: str
    passed: bool
    value: float | None
    limit: float | None
    margin: float | None
    time: float | None
    unit: str = "-"
    detail: str = ""

    def to_dict(self) -> dict:
        """Plain JSON-able dictionary (non-finite numbers become None)."""

        def clean(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "name": self.name,
            "passed": bool(self.passed),
            "value": clean(self.value),
            "limit": clean(self.limit),
            "margin": clean(self.margin),
            "time": clean(self.time),
            "unit": self.unit,
            "detail": self.detail,
        }


def _result(name, value, limit, margin, time, unit="-", detail="") -> RuleResult:
    value, time = float(value), (None if time is None else float(time))
    margin = float(margin)
    passed = bool(math.isfinite(margin) and margin > 0)
    return RuleResult(name, passed, value, float(limit), margin, time, unit, detail)


@dataclasses.dataclass(frozen=True)
class Rule:
    """Base of the rules: a name, a description and a note on the source of the threshold."""

    name: str = ""
    description: str = ""
    source_note: str = ""

    def check(
        self,
        res: Result,
        params: HoistParams,
        profile: Any,
        *,
        breaking_force: Any = None,
        emergency_stop: bool | None = None,
    ) -> RuleResult | None:
        """Evaluate on one (unbatched) run; returns a `RuleResult`, or None when not applicable."""
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class TensionDeviationRule(Rule):
    """Each rope's bottom tension within ``limit`` (fraction) of the mean of the ropes, after ``settle`` [s]."""

    name: str = "tension-deviation"
    description: str = "every rope's tension at the conveyance within the limit of the mean of all ropes"
    source_note: str = (
        "Many multi-rope hoist practices bound each rope's tension within 10 % of the mean; "
        "the limit is a user choice, not a code value."
    )
    limit: float = 0.10
    settle: float = SETTLE

    def check(self, res, params, profile, *, breaking_force=None, emergency_stop=None):
        dev = metrics.tension_deviation(res, self.settle)
        value = float(dev.overall)
        return _result(
            self.name,
            value,
            self.limit,
            (self.limit - value) / self.limit,
            dev.time,
            detail=f"largest on rope {int(dev.rope) + 1}",
        )


@dataclasses.dataclass(frozen=True)
class SlackRule(Rule):
    """No rope's bottom tension below ``min_fraction`` of the static share m_c g / k (0: no slack)."""

    name: str = "slack"
    description: str = "no rope tension below the minimum fraction of the static share (and no slack rope)"
    source_note: str = "User choice: the default 0 allows no slack at all; a positive fraction keeps a reserve."
    min_fraction: float = 0.0
    settle: float = 0.0

    def check(self, res, params, profile, *, breaking_force=None, emergency_stop=None):
        static = float(params.m_c * params.g / params.n_ropes)
        low = metrics.min_tension(res, self.settle)
        ratio = np.asarray(low.value) / static
        rope = int(np.argmin(ratio))
        value = float(ratio[rope])
        episodes = metrics.slack_episodes(res, settle=self.settle)
        count = int(np.sum(episodes.episodes))
        margin = value - self.min_fraction
        detail = f"lowest on rope {rope + 1}"
        if count:
            first = min((iv[0][0], i) for i, iv in enumerate(episodes.intervals) if iv)
            detail += f"; {count} slack episode(s), the first on rope {first[1] + 1} at {first[0]:.3f} s"
            margin = min(margin, 0.0)
        return _result(self.name, value, self.min_fraction, margin, np.asarray(low.time)[rope], detail=detail)


@dataclasses.dataclass(frozen=True)
class TightRopeRule(Rule):
    """No rope's peak bottom tension above ``max_factor`` times the static share ("tight-rope" trip)."""

    name: str = "tight-rope"
    description: str = "peak tension at the conveyance below the tight-rope trip multiple of the static share"
    source_note: str = "User choice: set the trip multiple of your tight-rope (overload) protection; 2.0 by default."
    max_factor: float = 2.0
    settle: float = SETTLE

    def check(self, res, params, profile, *, breaking_force=None, emergency_stop=None):
        dyn = metrics.dynamic_factor(res, params, settle=self.settle)
        factor = np.asarray(dyn.factor)
        rope = int(np.argmax(factor))
        value = float(factor[rope])
        return _result(
            self.name,
            value,
            self.max_factor,
            (self.max_factor - value) / self.max_factor,
            np.asarray(dyn.time)[rope],
            detail=f"largest on rope {rope + 1}",
        )


def is_emergency_stop(profile: Any) -> bool:
    """Whether ``profile`` describes an emergency stop (its ``to_dict()["kind"]``)."""
    to_dict = getattr(profile, "to_dict", None)
    return bool(to_dict and to_dict().get("kind") == "emergency-stop")


@dataclasses.dataclass(frozen=True)
class BrakeDecelerationRule(Rule):
    """Emergency-stop deceleration of the conveyance between ``lower`` and ``upper`` (m/s^2).

    The lower bound applies to the mean deceleration of the conveyance while braking (the brake
    must be effective): over the profile's ``brake_time`` .. ``stop_time`` where it has them (an
    ``EmergencyStop``), else wherever the drum slows down (a v < 0). The upper bound applies to the
    peak deceleration of the conveyance from the brake onset on, rope oscillation included (what
    the passengers feel). The result reports the side with the smaller margin.
    Applies only to emergency stops (detected from the profile, or ``emergency_stop=True``).
    """

    name: str = "brake-deceleration"
    description: str = "emergency-stop deceleration of the conveyance within the brake band"
    source_note: str = (
        "A band of 1.5 to 3.7 m/s^2 is common practice for conveyances carrying persons; "
        "set the band your regulations require (e.g. other limits for skips)."
    )
    lower: float = 1.5
    upper: float = 3.7

    def check(self, res, params, profile, *, breaking_force=None, emergency_stop=None):
        if not (is_emergency_stop(profile) if emergency_stop is None else emergency_stop):
            return None
        t = np.asarray(res.t)
        _, v, a = (np.broadcast_to(np.asarray(x), t.shape) for x in profile.kinematics(res.t))
        if hasattr(profile, "brake_time") and hasattr(profile, "stop_time"):  # jaxhoist.emergency.EmergencyStop
            window = (t >= float(profile.brake_time)) & (t < float(profile.stop_time))
        else:
            window = a * v < 0
        window &= v != 0
        if not window.any():
            return RuleResult(self.name, False, None, self.lower, None, None, "m/s^2", "no braking in the record")
        acc = a + np.asarray(res.conveyance_acc)[:, 0]
        mean = float(np.mean(-np.sign(v[window]) * acc[window]))
        t_brake = float(t[np.argmax(window)])
        cm = metrics.conveyance_motion(res, profile, settle=t_brake)
        peak = float(cm.peak_deceleration)
        low = (mean - self.lower) / self.lower
        high = (self.upper - peak) / self.upper
        if low <= high:
            return _result(
                self.name,
                mean,
                self.lower,
                low,
                t_brake,
                "m/s^2",
                f"mean deceleration while braking (from {t_brake:.3f} s); peak {peak:.3g} m/s^2",
            )
        return _result(
            self.name,
            peak,
            self.upper,
            high,
            cm.peak_deceleration_time,
            "m/s^2",
            f"peak deceleration of the conveyance; mean while braking {mean:.3g} m/s^2",
        )


@dataclasses.dataclass(frozen=True)
class SafetyFactorRule(Rule):
    """Rope safety factor (breaking force over peak tension) at least ``minimum``; needs a breaking force."""

    name: str = "safety-factor"
    description: str = "every rope's breaking force over its peak tension at least the minimum"
    source_note: str = (
        "User choice (5.0 by default): the required static/dynamic factor depends on the "
        "code, the hoist type and whether persons ride; enter your code's value."
    )
    minimum: float = 5.0
    settle: float = SETTLE

    def check(self, res, params, profile, *, breaking_force=None, emergency_stop=None):
        breaking_force = metrics.breaking_force_of(params, breaking_force)
        if breaking_force is None:
            return None
        sf = np.asarray(metrics.safety_factor(res, breaking_force, self.settle))
        peak = metrics.peak_tension_per_rope(res, self.settle, "both")
        rope = int(np.argmin(sf))
        value = float(sf[rope])
        return _result(
            self.name,
            value,
            self.minimum,
            (value - self.minimum) / self.minimum,
            np.asarray(peak.time)[rope],
            detail=f"lowest on rope {rope + 1}",
        )


#: The rule classes by name (for configuration files).
RULES = {
    cls.name: cls for cls in (TensionDeviationRule, SlackRule, TightRopeRule, BrakeDecelerationRule, SafetyFactorRule)
}


def default_rules() -> tuple[Rule, ...]:
    """Every rule with its default thresholds."""
    return tuple(cls() for cls in RULES.values())


def rules_from_config(config: dict) -> tuple[Rule, ...]:
    """The default rules with thresholds replaced from ``{rule name: {field: value}}``.

    A rule given as ``False`` is left out, e.g. ``{"tension-deviation": {"limit": 0.05}, "slack": False}``.
    """
    unknown = set(config) - set(RULES)
    if unknown:
        raise ValueError(f"unknown rule(s) {sorted(unknown)}; known: {', '.join(RULES)}")
    out = []
    for name, cls in RULES.items():
        body = config.get(name, {})
        if body is False:
            continue
        if not isinstance(body, dict):
            raise TypeError(f"rule {name!r} must be a table of thresholds or false, got {body!r}")
        fields = {f.name for f in dataclasses.fields(cls)} - {"name", "description", "source_note"}
        bad = set(body) - fields
        if bad:
            raise ValueError(f"rule {name!r} has no threshold(s) {sorted(bad)}; allowed: {', '.join(sorted(fields))}")
        out.append(cls(**body))
    return tuple(out)


def check_all(
    res: Result,
    params: HoistParams,
    profile: Any,
    rules: Any = None,
    breaking_force: Any = None,
    emergency_stop: bool | None = None,
) -> list[RuleResult]:
    """Evaluate ``rules`` (default `default_rules`) on one run; rules that do not apply are left out.

    Args:
        res: a single (unbatched) ``Result``.
        params: its ``HoistParams``; profile: its hoisting profile.
        rules: an iterable of `Rule`.
        breaking_force: the ropes' breaking force [N] (scalar or ``(k,)``) for the safety factor.
        emergency_stop: force the brake band on (True) or off (False); None detects it from the profile.
    """
    if np.ndim(res.t) != 1:
        raise ValueError("check_all takes a single run; index a batched Result first")
    results = (
        rule.check(res, params, profile, breaking_force=breaking_force, emergency_stop=emergency_stop)
        for rule in (default_rules() if rules is None else rules)
    )
    return [r for r in results if r is not None]
