"""Metrics against hand-computed values on synthetic results, and their gradients."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import metrics


class _R:
    def __init__(self, t, T, slack=None):
        self.t, self.tension_bottom = jnp.asarray(t), jnp.asarray(T)
        self.slack = jnp.zeros(self.tension_bottom.shape, bool) if slack is None else jnp.asarray(slack)


def _synthetic():
    t = np.linspace(0, 20, 2001)
    T1 = 100e3 + 8e3 * np.sin(t)
    T2 = 100e3 - 8e3 * np.sin(t) + 30e3 * (t < 2)  # a big start-up transient, excluded by settle
    return _R(t, np.stack([T1, T2], axis=1))


def test_hard_metrics_closed_form():
    r = _synthetic()
    # |T_i - mean| / mean = 8e3 |sin t| / 1e5 after t = 5 s: peak 0.08.
    np.testing.assert_allclose(float(metrics.tension_imbalance(r)), 0.08, rtol=1e-6)
    np.testing.assert_allclose(float(metrics.peak_tension(r)), 108e3, rtol=1e-6)
    np.testing.assert_allclose(float(metrics.min_tension_ratio(r)), 92e3 / 115e3, rtol=1e-6)  # T0 mean 115 kN
    assert float(metrics.slack_fraction(r)) == 0.0


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_rope_mean_and_imbalance_for_any_rope_count(k):
    T = np.random.default_rng(k).uniform(50e3, 150e3, size=(3, 40, k))
    np.testing.assert_allclose(np.asarray(metrics.rope_mean(jnp.asarray(T))), T.mean(-1, keepdims=True), rtol=1e-15)
    t = np.broadcast_to(np.linspace(0.0, 20.0, 40), (3, 40))
    mean = T.mean(-1, keepdims=True)
    want = np.where(t >= 5.0, np.max(np.abs(T - mean), -1) / mean[..., 0], -np.inf).max(-1)
    np.testing.assert_allclose(np.asarray(metrics.tension_imbalance(_R(t, T))), want, rtol=1e-14)
    soft = np.asarray(metrics.tension_imbalance(_R(t, T), smooth=True))
    assert np.all(soft >= want - 1e-12) and np.all(soft <= want + np.log(40 * k) / metrics.SHARPNESS)


def test_smooth_imbalance_bounds_and_converges():
    r = _synthetic()
    hard = float(metrics.tension_imbalance(r))
    gaps = []
    for s in (1e2, 1e3, 1e4, 1e5):
        soft = float(metrics.tension_imbalance(r, smooth=True, sharpness=s))
        n = int((np.asarray(r.t) >= 5).sum()) * 2
        assert hard - 1e-12 <= soft <= hard + np.log(n) / s
        gaps.append(soft - hard)
    assert gaps[-1] < 1e-4 and np.all(np.diff(gaps) < 0)


def test_metrics_batched_and_differentiable():
    r = _synthetic()
    rb = _R(np.broadcast_to(r.t, (3, *r.t.shape)), np.stack([r.tension_bottom * s for s in (1.0, 1.1, 0.9)]))
    out = np.asarray(metrics.tension_imbalance(rb))
    np.testing.assert_allclose(out, 0.08, rtol=1e-6)  # scale invariant

    def f(a):
        T = r.tension_bottom.at[:, 1].add(a)
        return metrics.tension_imbalance(_R(r.t, T), smooth=True)

    g = float(jax.grad(f)(0.0))
    fd = (float(f(1.0)) - float(f(-1.0))) / 2.0
    np.testing.assert_allclose(g, fd, rtol=1e-3)


# ---------------------------------------------------------------------------------------------
# Per-rope metrics, slack episodes, conveyance motion, resonance margin, summary (hand values)
# ---------------------------------------------------------------------------------------------
T_GRID = np.arange(2001) / 100.0  # 0 .. 20 s, dt = 0.01 s; t[1000] = 10.0 exactly


def _full(t, Tb, Tt=None, slack=None, acc=None, length=None):
    """A complete jh.Result from the given fields (zeros elsewhere; unknown newer fields None)."""
    n, k = Tb.shape
    z = np.zeros((n, k))
    fields = dict(
        t=t,
        length=30.0 + t if length is None else length,
        tension_bottom=Tb,
        tension_top=Tb + 50e3 if Tt is None else Tt,
        torque_top=z,
        torque_bottom=z,
        conveyance_disp=np.zeros((n, 3)),
        conveyance_acc=np.zeros((n, 3)) if acc is None else acc,
        slack=np.zeros((n, k), bool) if slack is None else slack,
        mask=np.ones((n, k)),
        deviation=z,
        constraint_residual=np.zeros(n),
        valid=np.ones(n, bool),
    )
    return jh.Result(**{f: (jnp.asarray(fields[f]) if f in fields else None) for f in jh.Result._fields})


def _three_ropes():
    """k = 3: rope 1 peaks at 130 kN at t = 12 s (and 500 kN at t = 2 s, before settling); rope 2
    is slack (0 N) on [10, 10.5) s, snaps to 180 kN at 10.6 s, is slack (-100 N) on [15, 15.04) s."""
    t = T_GRID
    T = np.full((len(t), 3), 100e3)
    T[1200, 0], T[200, 0] = 130e3, 500e3
    slack = np.zeros(T.shape, bool)
    T[1000:1050, 1], slack[1000:1050, 1] = 0.0, True
    T[1060, 1] = 180e3
    T[1500:1504, 1], slack[1500:1504, 1] = -100.0, True
    acc = np.zeros((len(t), 3))
    acc[1100, 0], acc[1300, 0], acc[1301, 0] = -1.0, -2.5, -2.0
    return _full(t, T, slack=slack, acc=acc)


class _Brake:
    """v = 4 m/s until t = 10 s, then braking at 2 m/s^2 to rest at t = 12 s (sign -1: hoisting)."""

    def __init__(self, sign=1.0):
        self.sign = sign

    def kinematics(self, t, side=0):
        t = jnp.asarray(t)
        v = jnp.where(t < 10, 4.0, jnp.maximum(4.0 - 2.0 * (t - 10), 0.0))
        a = jnp.where((t >= 10) & (t < 12), -2.0, 0.0)
        return 100.0 + 0 * t, self.sign * v, self.sign * a

    def to_dict(self):
        return {"kind": "test-brake"}


def test_per_rope_extremes_and_range():
    r = _three_ropes()
    peak = metrics.peak_tension_per_rope(r)
    np.testing.assert_array_equal(np.asarray(peak.value), [130e3, 180e3, 100e3])  # 500 kN at 2 s excluded
    np.testing.assert_allclose(np.asarray(peak.time), [12.0, 10.6, 5.0])
    low = metrics.min_tension(r)
    np.testing.assert_array_equal(np.asarray(low.value), [100e3, -100.0, 100e3])
    np.testing.assert_allclose(np.asarray(low.time), [5.0, 15.0, 5.0])
    np.testing.assert_array_equal(np.asarray(metrics.load_range(r)), [30e3, 180100.0, 0.0])
    np.testing.assert_array_equal(np.asarray(metrics.peak_tension_per_rope(r, end="top").value), [180e3, 230e3, 150e3])
    assert float(metrics.peak_tension_per_rope(r, settle=0.0).value[0]) == 500e3
    with pytest.raises(ValueError, match="end"):
        metrics.peak_tension_per_rope(r, end="middle")


def test_dynamic_factor_bottom_top_and_slack_flag():
    r = _three_ropes()
    d = metrics.dynamic_factor(r, static_tension=100e3)
    np.testing.assert_allclose(np.asarray(d.factor), [1.3, 1.8, 1.0], rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(d.went_slack), [False, True, False])
    p = jh.HoistParams.paper(n_ropes=3)
    static = 20e3 * 9.81 / 3
    expected = np.array([130e3, 180e3, 100e3]) / static
    np.testing.assert_allclose(np.asarray(metrics.dynamic_factor(r, p).factor), expected, rtol=1e-12)
    # Top: static m_c g / k + rho g l(t), l = 30 + t; rope 1 peaks at t = 12 (180 kN over l = 42 m).
    top = metrics.dynamic_factor(r, p, end="top")
    np.testing.assert_allclose(float(top.factor[0]), 180e3 / (static + 11.5 * 9.81 * 42.0), rtol=1e-12)
    np.testing.assert_allclose(float(top.factor[1]), 230e3 / (static + 11.5 * 9.81 * 40.6), rtol=1e-12)
    with pytest.raises(ValueError, match="params"):
        metrics.dynamic_factor(r)


def test_tension_deviation_per_rope_and_overall():
    r = _three_ropes()
    d = metrics.tension_deviation(r)
    # Worst sample t = 15.0: T = (100e3, -100, 100e3), mean 199900/3.
    np.testing.assert_allclose(np.asarray(d.per_rope), [100100 / 199900, 200200 / 199900, 100100 / 199900], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(d.per_rope_time), [15.0, 15.0, 15.0])
    np.testing.assert_allclose(float(d.overall), 200200 / 199900, rtol=1e-12)
    assert float(d.time) == 15.0 and int(d.rope) == 1
    np.testing.assert_allclose(float(d.overall), float(metrics.tension_imbalance(r)), rtol=1e-14)


def test_slack_episodes_counts_durations_and_snap():
    r = _three_ropes()
    s = metrics.slack_episodes(r)
    np.testing.assert_array_equal(s.episodes, [0, 2, 0])
    np.testing.assert_allclose(s.total_s, [0.0, 0.54, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.longest_s, [0.0, 0.5, 0.0], atol=1e-12)
    assert np.isnan(s.snap_peak[0]) and np.isnan(s.snap_peak[2]) and s.snap_peak[1] == 180e3
    assert s.intervals[1] == [(10.0, 10.5), (15.0, 15.04)] and s.intervals[0] == []
    assert metrics.slack_episodes(r, window=0.05).snap_peak[1] == 100e3  # 10.6 s is outside [10.5, 10.55]
    # A record that ends slack: the episode ends at the last sample, no snap.
    T = np.full((11, 1), 1e3)
    sl = np.zeros((11, 1), bool)
    sl[7:] = True
    e = metrics.slack_episodes(_full(np.arange(11) / 10, T, slack=sl))
    assert e.intervals[0] == [(0.7, 1.0)] and np.isnan(e.snap_peak[0])
    np.testing.assert_allclose(e.longest_s, [0.3])
    b = metrics.slack_episodes(jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), r))
    assert b.episodes.shape == (2, 3) and b.intervals[1][1] == s.intervals[1]


def test_safety_factor_scalar_and_per_rope():
    r = _three_ropes()  # top = bottom + 50 kN: peaks 180, 230, 150 kN
    np.testing.assert_allclose(np.asarray(metrics.safety_factor(r, 900e3)), [5.0, 900 / 230, 6.0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(metrics.safety_factor(r, np.array([900e3, 460e3, 300e3]))), [5, 2, 2])
    with pytest.raises(ValueError, match="breaking force"):
        metrics.safety_factor(r, None)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_conveyance_motion_peaks_and_mean_deceleration(sign):
    r = _three_ropes()
    r = r._replace(conveyance_acc=sign * r.conveyance_acc)
    m = jax.jit(lambda res: metrics.conveyance_motion(res, _Brake(sign)))(r)
    # Absolute acceleration (lowering): -2 while braking, -3 at 11.0 s, -2.5 at 13.0 s, -2.0 at 13.01 s.
    assert float(m.peak_acceleration) == 3.0 and float(m.peak_acceleration_time) == 11.0
    assert float(m.peak_deceleration) == 3.0 and float(m.peak_deceleration_time) == 11.0
    np.testing.assert_allclose(float(m.mean_deceleration), (199 * 2 + 3) / 200, rtol=1e-12)
    np.testing.assert_allclose(float(m.peak_jerk), 250.0, rtol=1e-9)  # 2.5 m/s^2 in 0.01 s
    np.testing.assert_allclose(float(m.peak_jerk_time), 12.995, rtol=1e-12)


def test_new_metrics_batched_shapes_and_values():
    r = _three_ropes()
    rb = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), r)
    rb = rb._replace(tension_bottom=rb.tension_bottom * jnp.array([1.0, 2.0])[:, None, None])
    peak = jax.jit(metrics.peak_tension_per_rope)(rb)
    np.testing.assert_array_equal(np.asarray(peak.value), [[130e3, 180e3, 100e3], [260e3, 360e3, 200e3]])
    d = jax.jit(metrics.tension_deviation)(rb)
    np.testing.assert_allclose(np.asarray(d.overall), [200200 / 199900] * 2, rtol=1e-12)  # scale invariant
    assert d.per_rope.shape == (2, 3) and d.rope.shape == (2,)


class _Ramp:
    """Fixed length 500 m but velocity c t (an excitation sweeping up through the spectrum)."""

    def __init__(self, c):
        self.c = c

    def kinematics(self, t, side=0):
        t = jnp.asarray(t)
        return 500.0 + 0 * t, self.c * t, self.c + 0 * t


def test_resonance_margin_crossing_exclusion_and_distance():
    p = jh.HoistParams.paper()
    f0 = float(jh.natural_frequencies(p, 500.0, 5, 8)[0])
    c = f0 * 2 * np.pi * 2.5 / 5.0  # rope 1 (1 lobe) meets f0 at t = 5 s, rope 2 (2 lobes) at 2.5 s
    dev = jh.DriveDeviation(kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]))
    r = metrics.resonance_margin(p, _Ramp(c), dev, np.linspace(0, 9.1, 8))
    assert r.margin == 0.0 and r.rope == 1 and r.mode == 0
    np.testing.assert_allclose([r.time, r.length, r.excitation_hz, r.natural_hz], [2.5, 500.0, f0, f0], rtol=1e-9)
    assert r.natural_hz_track.shape == (8, 8) and r.excitation_hz_track.shape == (8, 2)
    quiet2 = jh.DriveDeviation(kappa_s=jnp.array([1e-3, 0.0]), lobes=jnp.array([1.0, 2.0]))
    r1 = metrics.resonance_margin(p, _Ramp(c), quiet2, np.linspace(0, 9.1, 8))
    assert r1.rope == 0 and r1.margin == 0.0
    np.testing.assert_allclose(r1.time, 5.0, rtol=1e-9)
    near = metrics.resonance_margin(p, _Ramp(c), dev, np.linspace(0, 2.0, 5))  # rope 2 reaches 0.8 f0 at 2 s
    np.testing.assert_allclose(near.margin, 0.2, rtol=1e-9)
    assert (near.time, near.rope, near.mode) == (2.0, 1, 0)
    assert np.isinf(metrics.resonance_margin(p, _Ramp(c), jh.DriveDeviation(), [1.0, 2.0]).margin)  # nothing excited
    with pytest.raises(ValueError, match="count"):
        metrics.resonance_margin(p, _Ramp(c), dev, [1.0], count=0)


def test_summary_is_strict_json_with_hand_values():
    r = _three_ropes()
    p = jh.HoistParams.paper(n_ropes=3)
    s = json.loads(json.dumps(metrics.summary(r, p, _Brake(), breaking_force=900e3), allow_nan=False))
    assert s["peak_tension_bottom_N"] == [130e3, 180e3, 100e3]
    assert s["peak_tension_bottom_time_s"] == [12.0, 10.6, 5.0]
    assert s["min_tension_bottom_N"] == [100e3, -100.0, 100e3]
    assert s["went_slack"] == [False, True, False] and s["slack_episodes"] == [0, 2, 0]
    assert s["snap_peak_tension_N"] == [None, 180e3, None]
    assert s["slack_intervals_s"][1] == [[10.0, 10.5], [15.0, 15.04]]
    np.testing.assert_allclose(s["safety_factor"], [5.0, 900 / 230, 6.0], rtol=1e-12)
    np.testing.assert_allclose(s["dynamic_factor"], np.array([130e3, 180e3, 100e3]) / (20e3 * 9.81 / 3), rtol=1e-12)
    assert s["tension_deviation_max_rope"] == 2 and s["tension_deviation_max_time_s"] == 15.0
    np.testing.assert_allclose(s["conveyance_mean_deceleration_m_s2"], 2.005, rtol=1e-12)
    assert s["conveyance_peak_deceleration_m_s2"] == 3.0 and s["resonance_margin"] is None
    assert s["static_tension_N"] == 20e3 * 9.81 / 3 and s["valid"] is True
    assert metrics.summary(r, p, _Brake())["safety_factor"] is None
    with pytest.raises(ValueError, match="settle"):
        metrics.summary(r, p, _Brake(), settle=30.0)


def test_tolerance_units():
    u = metrics.tolerance_units(0.001, 0.002, 2.5)
    assert u == pytest.approx(
        {
            "radius_mm": 2.5,
            "diameter_mm": 5.0,
            "payout_mm_per_m": 1.0,
            "out_of_roundness_amplitude_mm": 5.0,
            "roundness_mm": 10.0,
        },
        rel=1e-12,
    )
    np.testing.assert_allclose(metrics.tolerance_units(np.array([0.0, 4e-4]), 0.0, 2.0)["diameter_mm"], [0.0, 1.6])


def test_breaking_force_from_argument_or_params():
    with_bf = type("P", (), {"breaking_force": jnp.array([1e6, 2e6])})()
    unset = type("P", (), {"breaking_force": float("nan")})()
    assert metrics.breaking_force_of(with_bf, 5e5) == 5e5
    np.testing.assert_array_equal(metrics.breaking_force_of(with_bf), [1e6, 2e6])
    assert metrics.breaking_force_of(unset) is None and metrics.breaking_force_of(jh.HoistParams.paper()) is None
