"""Motion profiles (values, closed forms, exact derivatives, dictionaries) and drive deviation."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import jaxhoist as jh
from jaxhoist.emergency import EmergencyStop
from jaxhoist.motion import ConstantLength, TrapezoidalProfile, profile_from_dict
from jaxhoist.profiles_scurve import SCurveProfile
from jaxhoist.profiles_tabulated import TabulatedProfile


def test_paper_profile_shape():
    p = jh.TrapezoidalProfile()
    np.testing.assert_allclose(float(p.duration), 112.0, rtol=1e-14)
    t = jnp.array([0.0, 8.0, 16.0, 56.0, 104.0, 112.0])
    l, v, _ = p.kinematics(t)
    np.testing.assert_allclose(np.asarray(l), [30, 62, 158, 798, 1534, 1566], rtol=1e-13)
    np.testing.assert_allclose(np.asarray(v), [0, 8, 16, 16, 8, 0], atol=1e-12)
    # One-sided limits at a jump of a(t).
    assert float(p.kinematics(16.0, -1)[2]) == 1.0 and float(p.kinematics(16.0, +1)[2]) == 0.0


def test_profile_derivatives_consistent():
    p = jh.TrapezoidalProfile(l0=50.0, l_max=300.0, v_max=20.0, a_max=0.8)  # triangular
    t = jnp.linspace(0.1, float(p.duration) - 0.1, 36)  # avoid the joints themselves
    dl = jax.vmap(jax.grad(lambda s: p.kinematics(s)[0]))(t)
    dv = jax.vmap(jax.grad(lambda s: p.kinematics(s)[1]))(t)
    _, v, a = p.kinematics(t)
    np.testing.assert_allclose(np.asarray(dl), np.asarray(v), atol=1e-12)
    np.testing.assert_allclose(np.asarray(dv), np.asarray(a), atol=1e-12)
    np.testing.assert_allclose(float(p.kinematics(1e3)[0]), 300.0, rtol=1e-14)


def test_deviation_derivatives_against_autodiff():
    prof = jh.TrapezoidalProfile()
    dev = jh.DriveDeviation(
        kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=jnp.array([0.2, -1.0]), xi=jnp.array([0.0, 1e-3])
    )
    R = 2.5

    def e_of_t(t):
        l, v, a = prof.kinematics(t)
        return dev.displacement(l, v, a, prof.l0, R)[0]

    for t in (3.0, 40.0, 100.0):
        l, v, a = prof.kinematics(t)
        _, de, dde = dev.displacement(l, v, a, prof.l0, R)
        np.testing.assert_allclose(np.asarray(jax.jacfwd(e_of_t)(t)), np.asarray(de), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(
            np.asarray(jax.jacfwd(jax.jacfwd(e_of_t))(t)), np.asarray(dde), rtol=1e-10, atol=1e-14
        )


def test_paper_deviation_and_broadcast():
    d = jh.DriveDeviation.paper(xi=0.001)
    np.testing.assert_allclose(np.asarray(d.xi), [0.0, 1e-3])
    np.testing.assert_allclose(np.asarray(d.lobes), [1.0, 2.0])
    with pytest.raises(ValueError, match="xi"):
        jh.DriveDeviation(xi=[0.0, 1e-3, 2e-3]).for_ropes(2)
    with pytest.raises(ValueError, match="lobes"):
        jh.DriveDeviation(lobes=1.5)


# ----------------------------------------------------------------------------------------------
# Profile interface: directions, S-curve, tabulated, emergency stop, dictionaries.
# ----------------------------------------------------------------------------------------------


def _np(*arrays):
    return [np.asarray(a) for a in arrays]


def _fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2.0 * h)


# One compiled program per profile structure and shape of t (eager dispatch is far slower).
_kin = jax.jit(lambda p, t: p.kinematics(t))


def test_trapezoidal_lower_values_exact():
    # Exactly representable values of the paper profile: the lowering path is unchanged.
    l, v, a = _np(*jh.TrapezoidalProfile().kinematics(jnp.array([0.0, 8.0, 16.0, 56.0, 104.0, 112.0, 150.0])))
    np.testing.assert_array_equal(l, [30, 62, 158, 798, 1534, 1566, 1566])
    np.testing.assert_array_equal(v, [0, 8, 16, 16, 8, 0, 0])
    np.testing.assert_array_equal(a, [1, 1, 0, 0, -1, 0, 0])


def test_trapezoidal_hoist_mirrors_lowering():
    low = TrapezoidalProfile(l0=50.0, l_max=700.0, v_max=12.0, a_max=0.75)
    up = low.replace(direction="hoist")
    assert float(up.start_length) == 700.0 and float(low.start_length) == 50.0
    assert float(up.kinematics(0.0)[0]) == 700.0
    np.testing.assert_array_equal(np.asarray(up.jump_times), np.asarray(low.jump_times))
    t = jnp.linspace(-1.0, float(low.duration) + 5.0, 301)
    for side in (-1, 0, 1):
        ll, vl, al = _np(*low.kinematics(t, side))
        lh, vh, ah = _np(*up.kinematics(t, side))
        np.testing.assert_allclose(lh, 750.0 - ll, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(vh, -vl)
        np.testing.assert_array_equal(ah, -al)
    assert float(up.kinematics(1e3)[0]) == 50.0
    assert float(up.kinematics(low.phase_times[0], -1)[2]) == -0.75  # accelerating upwards
    with pytest.raises(ValueError, match="direction = 'up'"):
        TrapezoidalProfile(direction="up")


# --- S-curve ------------------------------------------------------------------------------------

# (kwargs, duration in closed form, peak speed, peak acceleration)
SCURVE_CASES = [
    # all limits reached: T = v/a + a/j + D/v = 16 + 2 + 96
    ({}, 114.0, 16.0, 1.0),
    # v_max not reached, a_max reached: v^2 + (a^2/j) v = D a -> v = sqrt(101) - 1, T = 2 (v/a + a/j)
    ({"l0": 30.0, "l_max": 130.0}, 2.0 * (math.sqrt(101.0) + 1.0), math.sqrt(101.0) - 1.0, 1.0),
    # neither reached (D = 4 < 2 a^3/j^2 = 8): D = 2 v^1.5 / sqrt(j) -> v = 2^(1/3), T = 4 sqrt(v/j)
    ({"l0": 30.0, "l_max": 34.0}, 4.0 * 2.0 ** (2.0 / 3.0), 2.0 ** (1.0 / 3.0), math.sqrt(0.5 * 2.0 ** (1.0 / 3.0))),
    # v_max = 1 < a^2/j = 2: a peaks at sqrt(v j); T = 2 sqrt(v/j) + D/v
    ({"l0": 30.0, "l_max": 130.0, "v_max": 1.0}, 100.0 + 2.0 * math.sqrt(2.0), 1.0, math.sqrt(0.5)),
]


@pytest.mark.parametrize("kwargs, duration, v_peak, a_peak", SCURVE_CASES)
def test_scurve_closed_forms_and_limits(kwargs, duration, v_peak, a_peak):
    p = SCurveProfile(**kwargs)
    np.testing.assert_allclose(float(p.duration), duration, rtol=1e-13)
    bp = np.asarray(p.breakpoints)
    assert bp.shape == (8,) and bp[0] == 0.0 and np.all(np.diff(bp) >= 0)
    np.testing.assert_allclose(bp[-1], duration, rtol=1e-13)
    assert p.jump_times.shape == (0,)
    t = jnp.linspace(0.0, duration, 20001)
    _, v, a = _np(*_kin(p, t))
    _, v_bp, a_bp = _np(*_kin(p, jnp.asarray(bp)))
    # Peaks at the joints: a at the end of the first jerk phase, v at the end of the acceleration.
    np.testing.assert_allclose([a_bp[1], a_bp[2], -a_bp[5], -a_bp[6]], a_peak, rtol=1e-12)
    np.testing.assert_allclose([v_bp[3], v_bp[4]], v_peak, rtol=1e-12)
    assert a.max() <= a_peak * (1 + 1e-12) and -a.min() <= a_peak * (1 + 1e-12)
    assert v.max() <= v_peak * (1 + 1e-12) and v.min() >= 0.0
    # Jerk (finite differences of a) never exceeds j_max and reaches it.
    h = 1e-6
    jerk = np.asarray(_fd(lambda s: _kin(p, s)[2], t, h))
    assert np.abs(jerk).max() <= 0.5 * (1 + 1e-6) and np.abs(jerk).max() >= 0.5 * (1 - 1e-6)
    # Total travel: v is a polynomial of degree <= 2 on each phase, so 3-point Gauss-Legendre
    # integrates it exactly; also up to the middle of each phase against l.
    d = float(p.l_max - p.l0)
    nodes, weights = np.polynomial.legendre.leggauss(3)
    lo, hi = bp[:-1], bp[:-1] + np.array([1.0, 0.5])[:, None] * np.diff(bp)  # whole phases, half phases
    pts = 0.5 * (lo + hi)[..., None] + 0.5 * (hi - lo)[..., None] * nodes
    vq = np.asarray(_kin(p, jnp.asarray(pts))[1])
    pieces = 0.5 * (hi - lo) * (vq @ weights)
    np.testing.assert_allclose(pieces[0].sum(), d, rtol=1e-13)
    gone = np.r_[0.0, np.cumsum(pieces[0])][:-1] + pieces[1]
    np.testing.assert_allclose(np.asarray(_kin(p, jnp.asarray(hi[1]))[0]) - float(p.l0), gone, rtol=1e-12)
    assert float(p.kinematics(duration)[0]) == float(p.l_max)
    assert float(p.kinematics(duration + 10.0)[0]) == float(p.l_max)
    assert float(p.kinematics(0.0)[0]) == float(p.l0) == float(p.start_length)


@pytest.mark.parametrize("kwargs", [c[0] for c in SCURVE_CASES])
def test_scurve_continuity_at_breakpoints(kwargs):
    p = SCurveProfile(**kwargs)
    bp = jnp.asarray(p.breakpoints)
    d = 1e-7
    lm, vm, am = _np(*_kin(p, bp - d))
    lp, vp, ap = _np(*_kin(p, bp + d))
    assert np.all(np.abs(ap - am) <= 2 * d * float(p.j_max) * (1 + 1e-6) + 1e-12)
    assert np.all(np.abs(vp - vm) <= 2 * d * float(p.a_max) * (1 + 1e-6) + 1e-12)
    assert np.all(np.abs(lp - lm) <= 2 * d * float(p.v_max) * (1 + 1e-6) + 1e-10)


def test_scurve_derivatives_against_finite_differences():
    p = SCurveProfile(l0=40.0, l_max=900.0, v_max=10.0, a_max=0.8, j_max=0.3)
    bp = np.asarray(p.breakpoints)
    t = np.linspace(0.05, bp[-1] - 0.05, 400)
    t = jnp.asarray(t[np.min(np.abs(t[:, None] - bp[None, :]), axis=1) > 1e-3])
    _, v, a = _np(*_kin(p, t))
    h = 1e-4
    np.testing.assert_allclose(np.asarray(_fd(lambda s: _kin(p, s)[0], t, h)), v, rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(_fd(lambda s: _kin(p, s)[1], t, h)), a, rtol=0, atol=1e-9)
    dl = jax.jit(jax.vmap(jax.grad(lambda s: p.kinematics(s)[0])))(t)
    np.testing.assert_allclose(np.asarray(dl), v, rtol=1e-12, atol=1e-12)


def test_scurve_hoist_mirrored():
    low = SCurveProfile(l0=30.0, l_max=130.0)
    up = SCurveProfile(l0=30.0, l_max=130.0, direction="hoist")
    t = jnp.linspace(0.0, float(low.duration) + 1.0, 501)
    ll, vl, al = _np(*_kin(low, t))
    lh, vh, ah = _np(*_kin(up, t))
    np.testing.assert_allclose(lh, 160.0 - ll, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(vh, -vl)
    np.testing.assert_array_equal(ah, -al)
    assert float(up.start_length) == 130.0 == float(up.kinematics(0.0)[0])
    assert float(up.kinematics(1e3)[0]) == 30.0


def test_scurve_validation():
    with pytest.raises(ValueError, match="j_max = 0"):
        SCurveProfile(j_max=0.0)
    with pytest.raises(ValueError, match="l_max = 20"):
        SCurveProfile(l0=30.0, l_max=20.0)


# --- Tabulated ----------------------------------------------------------------------------------


def _knots(n=25, t_end=10.0, seed=0):
    rng = np.random.default_rng(seed)
    return np.sort(np.r_[0.0, rng.uniform(0.0, t_end, n - 2), t_end])


def test_tabulated_reproduces_cubic_and_quadratic():
    t = _knots()
    x = jnp.asarray(np.random.default_rng(1).uniform(0.0, 9.99, 50))
    cubic = (
        lambda s: 100 + 2 * s + 0.3 * s**2 + 0.05 * s**3,
        lambda s: 2 + 0.6 * s + 0.15 * s**2,
        lambda s: 0.6 + 0.3 * s,
    )
    quadratic = (lambda s: 40 + 1.5 * s + 0.25 * s**2, lambda s: 1.5 + 0.5 * s, lambda s: 0.5 + 0 * s)
    for f, df, ddf in (cubic, quadratic):
        p = TabulatedProfile(t, f(t))
        l, v, a = _np(*_kin(p, x))
        xs = np.asarray(x)
        np.testing.assert_allclose(l, f(xs), rtol=1e-12)
        np.testing.assert_allclose(v, df(xs), rtol=1e-9)
        np.testing.assert_allclose(a, ddf(xs), rtol=1e-9)


def test_tabulated_matches_scipy_not_a_knot_and_is_c2():
    t = _knots(40, 30.0, seed=3)
    y = 200.0 + 30.0 * np.sin(t / 3.0) + np.random.default_rng(4).normal(0, 0.5, t.size)
    p = TabulatedProfile(t, y)
    ref = CubicSpline(t, y, bc_type="not-a-knot")
    x = np.linspace(0.0, 30.0 - 1e-9, 777)
    l, v, a = _np(*_kin(p, jnp.asarray(x)))
    scale = np.abs(y).max()
    np.testing.assert_allclose(l, ref(x), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(v, ref(x, 1), rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(a, ref(x, 2), rtol=0, atol=1e-8 * scale)
    # One-sided values at the inner knots agree (C2), up to the third derivative times the offset.
    d = 1e-8
    knots = jnp.asarray(t[1:-1])
    grid = np.r_[x, t]
    for k in range(3):
        left, right = np.asarray(_kin(p, knots - d)[k]), np.asarray(_kin(p, knots + d)[k])
        bound = 2 * d * np.abs(ref(grid, k + 1)).max() * 1.01 + 1e-9
        assert np.all(np.abs(right - left) <= bound), k


def test_tabulated_ends_and_interface():
    t = np.array([0.0, 1.0, 2.5, 4.0, 5.0])
    p = TabulatedProfile(t, 10 + t**2)
    assert float(p.duration) == 5.0 and float(p.start_length) == 10.0 == float(p.l0)
    np.testing.assert_array_equal(np.asarray(p.jump_times), [0.0, 5.0])
    l, v, a = _np(*p.kinematics(jnp.array([5.0, 7.0, -1.0])))
    np.testing.assert_allclose(l, [35.0, 35.0, 10.0], rtol=1e-13)
    np.testing.assert_array_equal(v, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(a, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(float(p.kinematics(5.0, -1)[2]), 2.0, rtol=1e-10)  # left limit at the end
    np.testing.assert_allclose(float(p.kinematics(0.0, +1)[2]), 2.0, rtol=1e-10)
    assert float(p.kinematics(0.0, -1)[2]) == 0.0
    # Inside, a(t) is continuous: the one-sided values are identical (no restart requested).
    assert float(p.kinematics(2.5, -1)[2]) == float(p.kinematics(2.5, +1)[2])


@pytest.mark.parametrize(
    "t, l, match",
    [
        ([0.0, 1.0, 1.0, 2.0], [1.0, 2.0, 3.0, 4.0], r"t\[2\] = 1 s is not greater than t\[1\]"),
        ([0.5, 1.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0], r"t\[0\] = 0.5 s"),
        ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], "at least 4"),
        ([0.0, 1.0, 2.0, 3.0], [1.0, 2.0, 3.0], "equal lengths"),
        ([0.0, 1.0, 2.0, 3.0], [1.0, 2.0, np.nan, 4.0], r"l\[2\] = nan is not finite"),
        ([0.0, 1.0, 2.0, 3.0], [1.0, -2.0, 3.0, 4.0], r"l\[1\] = -2 m is out of range"),
        ([[0.0, 1.0, 2.0, 3.0]], [[1.0, 2.0, 3.0, 4.0]], "must be 1-D"),
    ],
)
def test_tabulated_bad_input(t, l, match):
    with pytest.raises(ValueError, match=match):
        TabulatedProfile(t, l)


def test_tabulated_csv_round_trip(tmp_path):
    t = np.linspace(0.0, 20.0, 41)
    # t,l: a quadratic length.
    f = tmp_path / "log_l.csv"
    f.write_text("t,l\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, 60 + 0.5 * t + 0.1 * t**2)))
    p = TabulatedProfile.from_csv(f)
    np.testing.assert_array_equal(np.asarray(p.t), t)
    again = profile_from_dict(p.to_dict())
    assert isinstance(again, TabulatedProfile) and again.to_dict() == p.to_dict()
    _, v, a = _np(*again.kinematics(jnp.array([3.3, 17.7])))
    np.testing.assert_allclose(v, [0.5 + 0.2 * 3.3, 0.5 + 0.2 * 17.7], rtol=1e-10)
    np.testing.assert_allclose(a, [0.2, 0.2], rtol=1e-9)
    # t,v: a linear velocity integrates to the exact quadratic from l0.
    g = tmp_path / "log_v.csv"
    g.write_text("t,v\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, 2.0 + 0.4 * t)))
    q = TabulatedProfile.from_csv(g, l0=25.0)
    np.testing.assert_allclose(np.asarray(q.l), 25.0 + 2.0 * t + 0.2 * t**2, rtol=1e-13)
    np.testing.assert_allclose(float(q.kinematics(7.25)[1]), 2.0 + 0.4 * 7.25, rtol=1e-10)
    # A quadratic velocity (a cubic length) is integrated exactly too.
    g.write_text("t,v\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, 1.0 + 0.03 * t**2)))
    q = TabulatedProfile.from_csv(g, l0=25.0)
    np.testing.assert_allclose(np.asarray(q.l), 25.0 + t + 0.01 * t**3, rtol=1e-13)


@pytest.mark.parametrize(
    "text, l0, match",
    [
        ("x,y\n0,1\n", None, r"row 1: header 'x,y'"),
        ("t,l\n0,1\n1,abc\n", None, r"row 3: '1,abc' must be two numbers"),
        ("t,l\n0,1\n1,2,3\n", None, r"row 3"),
        ("t,l\n0,1\n1,inf\n", None, r"row 3: .* not finite"),
        ("t,l\n0,1\n1,2\n1,3\n2,4\n", None, r"row 4: t\[2\] = 1 s is not greater"),
        ("t,l\n0,1\n1,2\n2,3\n", None, "at least 4"),
        ("t,v\n0,1\n1,2\n2,3\n3,3\n", None, "l0 .* is required"),
        ("t,l\n0,1\n1,2\n2,3\n3,3\n", 5.0, "l0 is only used"),
    ],
)
def test_tabulated_csv_errors(tmp_path, text, l0, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        TabulatedProfile.from_csv(f, l0=l0)
    assert "bad.csv" in str(info.value)


def test_tabulated_many_samples():
    t = np.linspace(0.0, 112.0, 100_001)
    p = TabulatedProfile(t, 30.0 + 8.0 * t**2 / 112.0)
    _, v, a = _np(*p.kinematics(jnp.array([0.1234, 55.5, 111.9])))
    np.testing.assert_allclose(v, 16.0 * np.array([0.1234, 55.5, 111.9]) / 112.0, rtol=1e-8)
    np.testing.assert_allclose(a, 16.0 / 112.0, rtol=1e-6)


# --- Emergency stop -----------------------------------------------------------------------------


def test_emergency_stop_during_cruise():
    base = TrapezoidalProfile()  # cruise at 16 m/s from 16 s to 96 s, l = 158 + 16 (t - 16)
    e = EmergencyStop(base, t_trip=50.0, deceleration=2.0, delay=0.5)
    t_b, l_b = 50.5, 158.0 + 16.0 * 34.5
    assert float(e.brake_time) == t_b
    np.testing.assert_allclose(float(e.duration), t_b + 16.0 / 2.0, rtol=1e-15)
    np.testing.assert_allclose(float(e.kinematics(100.0)[0]), l_b + 16.0**2 / (2 * 2.0), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(e.jump_times), [0.0, 16.0, t_b, t_b, t_b, 58.5], rtol=1e-15)
    t = jnp.linspace(t_b + 0.01, 58.49, 50)
    l, v, a = _np(*e.kinematics(t))
    s = np.asarray(t) - t_b
    np.testing.assert_array_equal(a, -2.0)
    np.testing.assert_allclose(v, 16.0 - 2.0 * s, rtol=1e-13)
    np.testing.assert_allclose(l, l_b + 16.0 * s - s**2, rtol=1e-13)
    # Before t_b the base is followed exactly; one-sided accelerations at the two new jumps.
    tt = jnp.array([3.0, 20.0, 50.0])
    for x, y in zip(e.kinematics(tt), base.kinematics(tt)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert [float(e.kinematics(t_b, s)[2]) for s in (-1, 0, 1)] == [0.0, -2.0, -2.0]
    assert [float(e.kinematics(58.5, s)[2]) for s in (-1, 0, 1)] == [-2.0, 0.0, 0.0]
    # l and v continuous at t_b and at the stop.
    d = 1e-7
    for tj in (t_b, 58.5):
        lm, vm, _ = _np(*e.kinematics(tj - d))
        lp, vp, _ = _np(*e.kinematics(tj + d))
        assert abs(lp - lm) <= 2 * d * 16.0 + 1e-10 and abs(vp - vm) <= 2 * d * 2.0 + 1e-12
    assert e.to_dict()["base"] == base.to_dict()


def test_emergency_stop_hoisting_and_s_curve_base():
    up = TrapezoidalProfile(direction="hoist")  # v = -t during the first 16 s
    e = EmergencyStop(up, t_trip=10.0, deceleration=4.0)
    np.testing.assert_allclose(float(e.stop_time), 10.0 + 10.0 / 4.0, rtol=1e-15)
    l_b = 1566.0 - 50.0
    l, v, a = _np(*e.kinematics(jnp.array([11.0, 12.5, 20.0])))
    np.testing.assert_array_equal(a, [4.0, 0.0, 0.0])
    np.testing.assert_allclose(v, [-6.0, 0.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(l, [l_b - 10.0 + 2.0, l_b - 12.5, l_b - 12.5], rtol=1e-14)
    assert float(e.start_length) == 1566.0
    # S-curve base tripped while accelerating (t = 1 s: v = j t^2 / 2 = 0.25 m/s, l = 30 + j t^3 / 6).
    s = EmergencyStop(SCurveProfile(), t_trip=1.0, deceleration=0.5)
    np.testing.assert_allclose(float(s.duration), 1.5, rtol=1e-14)
    np.testing.assert_allclose(float(s.kinematics(5.0)[0]), 30.0 + 0.5 / 6 + 0.25**2 / 1.0, rtol=1e-14)
    assert s.jump_times.shape == (2,)


def test_emergency_stop_at_rest_and_validation():
    e = EmergencyStop(TrapezoidalProfile(), t_trip=0.0, deceleration=1.0)  # v(0) = 0: nothing happens
    assert float(e.duration) == 0.0
    np.testing.assert_array_equal(np.asarray(e.kinematics(jnp.array([0.0, 5.0]))[0]), [30.0, 30.0])
    with pytest.raises(ValueError, match=r"t_trip = 110 s .* must be < base.duration = 112"):
        EmergencyStop(TrapezoidalProfile(), t_trip=110.0, deceleration=1.0, delay=2.0)
    with pytest.raises(ValueError, match="deceleration = 0"):
        EmergencyStop(TrapezoidalProfile(), t_trip=5.0, deceleration=0.0)
    with pytest.raises(ValueError, match="delay = -1"):
        EmergencyStop(TrapezoidalProfile(), t_trip=5.0, deceleration=1.0, delay=-1.0)
    with pytest.raises(ValueError, match="t_trip = nan"):
        EmergencyStop(TrapezoidalProfile(), t_trip=float("nan"), deceleration=1.0)
    with pytest.raises(ValueError, match="base = dict is not a motion profile"):
        EmergencyStop({"kind": "constant"}, t_trip=1.0, deceleration=1.0)


# --- Dictionaries, jit and gradients ------------------------------------------------------------

ALL_PROFILES = [
    TrapezoidalProfile(direction="hoist"),
    SCurveProfile(l0=20.0, l_max=500.0, v_max=9.0, a_max=0.7, j_max=0.4),
    TabulatedProfile(np.linspace(0.0, 9.0, 10), 50.0 + np.linspace(0.0, 9.0, 10) ** 2),
    EmergencyStop(SCurveProfile(direction="hoist"), t_trip=20.0, deceleration=3.0, delay=0.25),
    ConstantLength(length=321.0, duration=4.0),
]


@pytest.mark.parametrize("profile", ALL_PROFILES, ids=lambda p: type(p).__name__)
def test_dict_round_trip_and_jit(profile):
    d = profile.to_dict()
    assert json.loads(json.dumps(d)) == d
    again = profile_from_dict(d)
    assert type(again) is type(profile) and again.to_dict() == d
    t = jnp.array([0.0, 3.0, 7.5])
    for x, y in zip(jax.jit(lambda p: p.kinematics(t))(profile), profile.kinematics(t)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-14, atol=1e-14)
    assert float(profile.kinematics(0.0)[0]) == float(profile.start_length)
    # Jump times: concrete fields take NumPy (no dispatch per operation), traced ones
    # jax.numpy; the two agree.
    traced = jax.jit(lambda p: p.jump_times)(profile)
    np.testing.assert_allclose(np.asarray(traced), np.asarray(profile.jump_times), rtol=1e-15, atol=0.0)


def test_concrete_jump_times_are_numpy_and_serve_traced_brakes():
    tab = TabulatedProfile(np.linspace(0.0, 9.0, 10), 50.0 + np.linspace(0.0, 9.0, 10) ** 2)
    assert isinstance(TrapezoidalProfile().jump_times, np.ndarray) and isinstance(tab.jump_times, np.ndarray)
    # A brake time under a trace: the base's NumPy jump times meet a traced t_b in jnp.where.
    stop = lambda t: EmergencyStop(TrapezoidalProfile(), t_trip=t, deceleration=2.0).jump_times
    np.testing.assert_allclose(np.asarray(jax.jit(stop)(50.0)), np.asarray(stop(50.0)), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(stop(50.0)), [0.0, 16.0, 50.0, 50.0, 50.0, 58.0], rtol=1e-15)


def test_is_profile_does_not_evaluate_properties():
    from jaxhoist.motion import is_profile

    class Probe(TrapezoidalProfile):
        @property
        def jump_times(self):
            raise AssertionError("is_profile evaluated jump_times")

    class Forwarding:  # forwards every attribute to a profile (asked with hasattr)
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            return getattr(self.inner, name)

    assert is_profile(Probe()) and is_profile(ConstantLength()) and is_profile(Forwarding(ConstantLength()))
    assert not is_profile({"kind": "constant"}) and not is_profile(jh.HoistParams.paper())
    assert not is_profile(Forwarding({"kind": "constant"}))
    with pytest.raises(TypeError, match="profile must be a motion profile .*got dict"):
        jh.simulate(jh.HoistParams.paper(), {"kind": "constant"}, jh.DriveDeviation.paper())


def test_kinds_and_dict_errors():
    kinds = [p.to_dict()["kind"] for p in ALL_PROFILES]
    assert kinds == ["trapezoidal", "s-curve", "tabulated", "emergency-stop", "constant"]
    with pytest.raises(ValueError, match="kind = 'spline' is unknown"):
        profile_from_dict({"kind": "spline"})
    with pytest.raises(ValueError, match="key 'speed' is not valid for kind 'trapezoidal'"):
        profile_from_dict({"kind": "trapezoidal", "speed": 3.0})
    with pytest.raises(ValueError, match="needs the key 'deceleration'"):
        profile_from_dict({"kind": "emergency-stop", "base": {"kind": "constant"}, "t_trip": 1.0})
    with pytest.raises(ValueError, match="key 'bogus' is not valid for kind 'constant'"):
        profile_from_dict(
            {"kind": "emergency-stop", "base": {"kind": "constant", "bogus": 1}, "t_trip": 1.0, "deceleration": 1.0}
        )


def _check_grad(make, x0, t, rel_step=1e-6, rtol=1e-6):
    f = lambda x: make(x).kinematics(t)[0]
    g = jax.jit(jax.grad(f))(x0)
    h = rel_step * max(1.0, abs(x0))
    fp, fm = np.asarray(jax.jit(jax.vmap(f))(jnp.array([x0 + h, x0 - h])))
    fd = (fp - fm) / (2 * h)
    np.testing.assert_allclose(float(g), fd, rtol=rtol)
    assert abs(fd) > 1e-6  # the derivative is not trivially zero


def test_gradients_against_finite_differences():
    # Trapezoidal: d l(t) / d v_max during deceleration of a hoisting trip.
    _check_grad(lambda x: TrapezoidalProfile(v_max=x, direction="hoist"), 16.0, 100.0)
    # S-curve: d l(t) / d j_max during the first jerk phase.
    _check_grad(lambda x: SCurveProfile(j_max=x), 0.5, 1.5)
    # Tabulated: d l(t) / d l_k through the spline moments.
    t = np.linspace(0.0, 9.0, 10)
    base = 50.0 + t**2
    _check_grad(lambda x: TabulatedProfile(t, jnp.asarray(base).at[4].set(x)), float(base[4]), 4.6)
    # Emergency stop: d l(t) / d deceleration after the stop (-v_b^2 / (2 d^2) = -32).
    _check_grad(lambda x: EmergencyStop(TrapezoidalProfile(), 50.0, x), 2.0, 70.0)
    e = EmergencyStop(TrapezoidalProfile(), 50.0, 2.0)
    g_e = jax.jit(jax.grad(lambda p: p.kinematics(70.0)[0]))(e)
    np.testing.assert_allclose(float(g_e.deceleration), -32.0, rtol=1e-14)
    # Gradient with respect to the profile pytree itself (tabulated: flows to the samples).
    p = TabulatedProfile(t, base)
    gp = jax.jit(jax.grad(lambda q: q.kinematics(4.6)[0]))(p)
    direct = jax.jit(jax.grad(lambda y: TabulatedProfile(t, y).kinematics(4.6)[0]))(jnp.asarray(base))
    np.testing.assert_allclose(np.asarray(gp.l), np.asarray(direct), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(float(np.sum(np.asarray(gp.l))), 1.0, rtol=1e-12)  # a uniform shift moves l(t)
