"""Design rules on synthetic runs with known bad samples: pass/fail, value, margin and time by hand."""

import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import rules

T = np.arange(2001) / 100.0  # 0 .. 20 s
STATIC = 20e3 * 9.81 / 2  # the paper's static share per rope [N]
PARAMS = jh.HoistParams.paper()


def _run(bad=True, slack_at=None, slack_tension=-10.0, acc_spike=None):
    """k = 2: 104 / 96 kN (4 % from the mean) everywhere; with ``bad``, 130 / 70 kN at t = 13.37 s."""
    n = len(T)
    Tb = np.tile([104e3, 96e3], (n, 1))
    if bad:
        Tb[1337] = [130e3, 70e3]
    slack = np.zeros((n, 2), bool)
    if slack_at is not None:
        i = round(slack_at * 100)
        Tb[i, 1], slack[i, 1] = slack_tension, True
    acc = np.zeros((n, 3))
    if acc_spike is not None:
        acc[round(acc_spike[0] * 100), 0] = acc_spike[1]
    z = np.zeros((n, 2))
    fields = dict(
        t=T,
        length=30.0 + T,
        tension_bottom=Tb,
        tension_top=Tb + 50e3,
        torque_top=z,
        torque_bottom=z,
        conveyance_disp=np.zeros((n, 3)),
        conveyance_acc=acc,
        slack=slack,
        mask=1.0 - slack,
        deviation=z,
        constraint_residual=np.zeros(n),
        valid=np.ones(n, bool),
    )
    return jh.Result(**{f: (jnp.asarray(fields[f]) if f in fields else None) for f in jh.Result._fields})


class _Stop:
    """v = 4 m/s, braking at ``decel`` m/s^2 from t = 10 s to rest; to_dict kind ``kind``."""

    def __init__(self, decel=2.0, kind="emergency-stop"):
        self.decel, self.kind = decel, kind

    def kinematics(self, t, side=0):
        t = jnp.asarray(t)
        stop = 10.0 + 4.0 / self.decel
        v = jnp.where(t < 10, 4.0, jnp.maximum(4.0 - self.decel * (t - 10), 0.0))
        return 100.0 + 0 * t, v, jnp.where((t >= 10) & (t < stop), -self.decel, 0.0)

    def to_dict(self):
        return {"kind": self.kind}


def test_tension_deviation_rule_passes_and_fails_at_the_bad_sample():
    rule = rules.TensionDeviationRule()
    ok = rule.check(_run(bad=False), PARAMS, _Stop())
    assert ok.passed and ok.limit == 0.10
    np.testing.assert_allclose([ok.value, ok.margin], [0.04, 0.6], rtol=1e-12)
    bad = rule.check(_run(), PARAMS, _Stop())
    assert not bad.passed and bad.time == 13.37 and "rope 1" in bad.detail
    np.testing.assert_allclose([bad.value, bad.margin], [0.3, (0.1 - 0.3) / 0.1], rtol=1e-12)
    tight = rules.TensionDeviationRule(limit=0.05).check(_run(bad=False), PARAMS, _Stop())
    assert tight.passed and tight.limit == 0.05
    np.testing.assert_allclose(tight.margin, 0.2, rtol=1e-12)
    assert not rules.TensionDeviationRule(limit=0.03).check(_run(bad=False), PARAMS, _Stop()).passed


def test_slack_rule_minimum_fraction_and_slack_flag():
    ok = rules.SlackRule().check(_run(), PARAMS, _Stop())
    assert ok.passed and ok.time == 13.37
    np.testing.assert_allclose([ok.value, ok.margin], [70e3 / STATIC, 70e3 / STATIC], rtol=1e-12)
    reserve = rules.SlackRule(min_fraction=0.8).check(_run(), PARAMS, _Stop())
    assert not reserve.passed and reserve.time == 13.37
    np.testing.assert_allclose(reserve.margin, 70e3 / STATIC - 0.8, rtol=1e-12)
    slack = rules.SlackRule().check(_run(slack_at=16.0), PARAMS, _Stop())
    assert not slack.passed and slack.time == 16.0 and "rope 2 at 16.000 s" in slack.detail
    np.testing.assert_allclose(slack.value, -10.0 / STATIC, rtol=1e-12)
    # Flagged slack with a positive recorded tension (a smooth contact) still fails.
    soft = rules.SlackRule().check(_run(slack_at=17.0, slack_tension=50e3), PARAMS, _Stop())
    assert not soft.passed and soft.margin == 0.0


def test_tight_rope_rule():
    ok = rules.TightRopeRule().check(_run(), PARAMS, _Stop())
    assert ok.passed and ok.limit == 2.0
    np.testing.assert_allclose(ok.margin, (2.0 - 130e3 / STATIC) / 2.0, rtol=1e-12)
    trip = rules.TightRopeRule(max_factor=1.2).check(_run(), PARAMS, _Stop())
    assert not trip.passed and trip.time == 13.37 and "rope 1" in trip.detail
    np.testing.assert_allclose(trip.value, 130e3 / STATIC, rtol=1e-12)


def test_brake_band_only_for_emergency_stops():
    rule = rules.BrakeDecelerationRule()
    assert rule.check(_run(), PARAMS, _Stop(kind="trapezoidal")) is None
    assert rule.check(_run(), PARAMS, _Stop(), emergency_stop=False) is None
    forced = rule.check(_run(), PARAMS, _Stop(kind="trapezoidal"), emergency_stop=True)
    assert forced is not None and forced.passed
    # 2 m/s^2: margins (2 - 1.5)/1.5 below and (3.7 - 2)/3.7 above: the lower side is reported.
    ok = rule.check(_run(), PARAMS, _Stop())
    assert ok.passed and ok.limit == 1.5 and ok.time == 10.0 and ok.unit == "m/s^2"
    np.testing.assert_allclose([ok.value, ok.margin], [2.0, 0.5 / 1.5], rtol=1e-12)
    # A conveyance bounce of 2.5 m/s^2 more at t = 11 s: peak deceleration 4.5 > 3.7.
    harsh = rule.check(_run(acc_spike=(11.0, -2.5)), PARAMS, _Stop())
    assert not harsh.passed and harsh.limit == 3.7 and harsh.time == 11.0
    np.testing.assert_allclose([harsh.value, harsh.margin], [4.5, (3.7 - 4.5) / 3.7], rtol=1e-12)
    weak = rule.check(_run(), PARAMS, _Stop(decel=1.0))
    assert not weak.passed and weak.value == 1.0 and weak.limit == 1.5 and weak.time == 10.0


def test_safety_factor_rule_needs_a_breaking_force():
    rule = rules.SafetyFactorRule()
    assert rule.check(_run(), PARAMS, _Stop()) is None
    low = rule.check(_run(), PARAMS, _Stop(), breaking_force=800e3)  # peak at the drum 130 + 50 kN
    assert not low.passed and low.time == 13.37 and "rope 1" in low.detail
    np.testing.assert_allclose([low.value, low.margin], [800 / 180, (800 / 180 - 5) / 5], rtol=1e-12)
    # Taken from params.breaking_force when not given (the field HoistParams will gain).
    p = types.SimpleNamespace(m_c=20e3, g=9.81, n_ropes=2, rho=PARAMS.rho, breaking_force=1.8e6)
    from_params = rule.check(_run(), p, _Stop())
    assert from_params.passed
    np.testing.assert_allclose(from_params.value, 10.0, rtol=1e-12)


def test_check_all_defaults_and_json():
    res = _run(slack_at=16.0)
    out = rules.check_all(res, PARAMS, _Stop(kind="trapezoidal"))
    assert [r.name for r in out] == ["tension-deviation", "slack", "tight-rope"]  # no brake band, no breaking force
    assert [r.passed for r in out] == [False, False, True]
    out = rules.check_all(res, PARAMS, _Stop(), breaking_force=2e6)
    assert [r.name for r in out] == ["tension-deviation", "slack", "tight-rope", "brake-deceleration", "safety-factor"]
    d = json.loads(json.dumps([r.to_dict() for r in out], allow_nan=False))
    assert set(d[0]) >= {"name", "passed", "value", "limit", "margin", "time"}
    nan = rules.RuleResult("x", False, float("nan"), 1.0, float("-inf"), None)
    assert nan.to_dict()["value"] is None and nan.to_dict()["margin"] is None
    with pytest.raises(ValueError, match="single run"):
        rules.check_all(jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), res), PARAMS, _Stop())


def test_rules_from_config():
    rs = rules.rules_from_config({"tension-deviation": {"limit": 0.05}, "brake-deceleration": False})
    assert [r.name for r in rs] == ["tension-deviation", "slack", "tight-rope", "safety-factor"]
    assert rs[0].limit == 0.05 and rs[0].source_note
    assert [r.name for r in rules.default_rules()] == list(rules.RULES)
    with pytest.raises(ValueError, match="unknown rule"):
        rules.rules_from_config({"colour": {}})
    with pytest.raises(ValueError, match="no threshold"):
        rules.rules_from_config({"slack": {"limit": 1.0}})
    with pytest.raises(TypeError):
        rules.rules_from_config({"slack": 3})


def test_brake_band_on_an_emergency_stop_profile():
    emergency = pytest.importorskip("jaxhoist.emergency")

    def stop(decel):  # brakes from 4 m/s at t = 10 s
        base = jh.TrapezoidalProfile(l0=30.0, l_max=130.0, v_max=4.0, a_max=1.0)
        return emergency.EmergencyStop(base=base, t_trip=9.5, delay=0.5, deceleration=decel)

    assert rules.is_emergency_stop(stop(2.5)) and not rules.is_emergency_stop(jh.TrapezoidalProfile())
    res = _run(acc_spike=(10.8, -0.5))  # a conveyance bounce of 0.5 m/s^2 more at t = 10.8 s
    # 2.5 m/s^2: margins (2.5 - 1.5)/1.5 below, (3.7 - 3.0)/3.7 above: the peak (upper side) binds.
    r = {r.name: r for r in rules.check_all(res, PARAMS, stop(2.5))}["brake-deceleration"]
    assert r.passed and (r.value, r.limit, r.time) == (3.0, 3.7, 10.8) and "mean while braking 2.5 m/s^2" in r.detail
    # 1.6 m/s^2: the mean binds; window [10, 12.5) s = 250 samples, one 0.5 m/s^2 higher.
    r = rules.BrakeDecelerationRule().check(res, PARAMS, stop(1.6))
    assert r.passed and r.limit == 1.5 and r.time == 10.0
    np.testing.assert_allclose(r.value, (249 * 1.6 + 2.1) / 250, rtol=1e-12)
    assert not rules.BrakeDecelerationRule(lower=1.7).check(res, PARAMS, stop(1.6)).passed
