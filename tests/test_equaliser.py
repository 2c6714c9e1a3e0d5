"""Tension equaliser (docs/equaliser.md): closed forms, conservation laws, stops, the solver paths.

Most runs share one compiled simulation (k = 2, incompressible, CFG): the first 4 s of the
paper's descent (l = 30 -> 38 m, v = 0 -> 4 m/s), n = 3, dt = 2 ms.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import constraints as cons
from jaxhoist import driver
from jaxhoist import equaliser as eqm
from jaxhoist import verification as vf
from jaxhoist.assembly import Layout, assemble
from jaxhoist.kkt import solve_kkt
from jaxhoist.newmark import step_matrix

PAPER = jh.HoistParams.paper()
PROFILE = jh.TrapezoidalProfile()
CFG = jh.SolverConfig(n_elements=3, dt=2e-3, t_end=4.0, record_every=5)
XI = 1e-3
QA = float(PAPER.Qa[0])
L0 = float(PROFILE.l0)
C = eqm.DEFAULT_DAMPING


def _run(params, xi=XI, kappa_s=0.0, cfg=CFG):
    res = jh.simulate(params, PROFILE, jh.DriveDeviation.paper(xi=xi, kappa_s=kappa_s), cfg)
    v = np.asarray(PROFILE.kinematics(res.t)[1])
    return res, np.asarray(res.t), np.asarray(res.length), v


@pytest.mark.slow
def test_quasi_static_equal_tensions_and_stroke_closed_form():
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=0.5))
    res, t, l, v = _run(P)
    y, T = np.asarray(res.equaliser_stroke), np.asarray(res.tension_bottom)
    assert bool(np.all(res.valid)) and float(np.max(res.constraint_residual)) < 1e-15
    # Volume: sum_i A_i y_i = 0 to round-off at every sample (equal areas: y_1 = -y_2).
    assert np.abs(y.sum(axis=1)).max() < 1e-17
    # Stroke: y_2 = xi (l - l0) / k, less the damper's lag: the tension difference c (y_2' - y_1')
    # = c xi v stretches the ropes differently by c xi v l / Qa, shared by the two cylinders.
    late = t >= 1.0
    closed = XI * (l - L0) / 2
    lag = C * XI * v * l / (2 * QA)
    assert np.abs(y[:, 1] - (closed - lag))[late].max() < 1e-5  # m; measured 6e-6 (y_2 = 4 mm at 4 s)
    assert np.abs(y[:, 1] - closed).max() < 6e-5
    # Tensions: T_1 - T_2 = c xi v (the damper) to within the dynamic part, against the rigid
    # attachment's quasi-static Qa xi (l - l0) / l (37 kN at 4 s).
    dT = T[:, 0] - T[:, 1]
    assert np.abs(dT - C * XI * v)[late].max() < 30.0  # N; measured 3-20 N
    rigid = QA * XI * (l - L0) / l
    assert np.all(np.abs(dT)[late] < 0.04 * rigid[late])


def test_unequal_areas_share_the_load_in_the_area_ratio():
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=0.5, area=[0.012, 0.008]))
    res, t, _, _ = _run(P)
    T, y = np.asarray(res.tension_bottom), np.asarray(res.equaliser_stroke)
    A = np.array([0.012, 0.008])
    assert np.abs(y @ A).max() < 1e-18  # m^3
    # Static start: T_1 / T_2 = A_1 / A_2 = 1.5 exactly for the reactions; the strain-based
    # tension of eq. (6) differs from the reaction by (Qb - Qc) phi / 2 (docs/model.md).
    np.testing.assert_allclose(T[0, 0] / T[0, 1], 1.5, rtol=2e-4)
    np.testing.assert_allclose(T[0].sum(), float(PAPER.m_c * PAPER.g), rtol=2e-3)
    # In motion each piston balances the common pressure: T_i + c y_i' + m_p y_i'' = A_i p. The
    # heave of the conveyance (the start-up transient) stretches the unequally loaded ropes
    # differently, so the pistons move and the damper shifts the plain ratio T_1 / T_2 by ~2 %.
    ratio_err = np.abs(T[:, 0] / T[:, 1] - 1.5).max()
    p = (T + C * np.gradient(y, t, axis=0)) / A
    spread = np.abs(p[:, 0] / p[:, 1] - 1.0)
    assert 5e-3 < ratio_err < 5e-2
    assert spread.max() < 2e-3, spread.max()  # the balance with the damper force


def test_stroke_limit_continues_as_rigid_model_with_offset():
    S = 2e-3
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=S))
    res, t, l, v = _run(P)
    y, T = np.asarray(res.equaliser_stroke), np.asarray(res.tension_bottom)
    assert bool(np.all(res.valid))
    assert np.abs(y).max() <= S * (1 + 1e-12)  # no overshoot beyond the stop
    # Contact where the free cylinder's stroke xi (l - l0) / 2 - lag reaches S: t = 2.85 s.
    t_stop = float(eqm.first_stop_time(res, P))
    free = XI * (l - L0) / 2 - C * XI * v * l / (2 * QA)
    t_closed = t[np.argmax(free >= S)]
    assert abs(t_stop - t_closed) <= 0.011, (t_stop, t_closed)
    after = t >= t_stop
    np.testing.assert_allclose(y[after], np.broadcast_to([-S, S], y[after].shape), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.asarray(eqm.stroke_reserve(res, P)), [0.0, 0.0])
    # Rigid attachments with the deviation shifted by the stroke (e_1 + S, e_2 - S): the same
    # response once the contact transient has decayed.
    rigid = _rigid_shifted(jnp.array([S, -S]))
    Tr = np.asarray(rigid.tension_bottom)
    settled = t >= t_stop + 0.3
    assert np.abs(T - Tr)[settled].max() < 150.0  # N; measured 95 N
    assert (T[-1, 0] - T[-1, 1]) > 15e3  # the imbalance grows again, as in the rigid model


class _Shifted:
    """A drive deviation plus constant per-rope offsets [m] (test helper)."""

    def __init__(self, base, offset):
        self.base, self.offset = base, offset

    def for_ropes(self, k):
        return _Shifted(self.base.for_ropes(k), self.offset)

    def displacement(self, length, velocity, acceleration, l0, R):
        e, de, dde = self.base.displacement(length, velocity, acceleration, l0, R)
        return e + self.offset, de, dde


def _rigid_shifted(offset):
    dev = _Shifted(jh.DriveDeviation.paper(xi=XI, kappa_s=0.0), offset)
    n = driver.n_records(PROFILE, CFG)
    return jax.jit(lambda: driver.run_impl(PAPER, PROFILE, dev, CFG, n))()


def test_stop_engages_and_releases_with_the_drum_swing():
    # Out-of-roundness alone: the free cylinders would follow (e_1 - e_2) / 2 (up to 2.1 mm in
    # 4 s); with 1 mm of stroke cylinder 1 reaches its upper stop and leaves it again when the
    # swing returns (rigid-with-offset tensions reverse exactly where the free stroke is back at S).
    S = 1e-3
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=S))
    res, t, l, _ = _run(P, xi=0.0, kappa_s=1e-3)
    y, e = np.asarray(res.equaliser_stroke), np.asarray(res.deviation)
    assert bool(np.all(res.valid)) and np.abs(y).max() <= S * (1 + 1e-12)
    at = np.abs(y[:, 0]) >= S * (1 - 1e-12)
    edges = np.flatnonzero(np.diff(at.astype(int)))
    assert len(edges) == 2 and at[edges[0] + 1] and not at[edges[1] + 1], edges
    # The free cylinder's stroke: (e_1 - e_2) / 2, less the lag c y_1' l / Qa of the damper.
    # Contact where it reaches S; release where the stop's reaction reverses: with the piston
    # held at S the ropes are rigid with offsets, T_1 - T_2 = (2 S - (e_1 - e_2)) Qa / l (no lag).
    swing = (e[:, 0] - e[:, 1]) / 2
    free = swing - C * np.gradient(swing, t) * l / QA
    t_contact, t_release = t[edges[0] + 1], t[edges[1] + 1]
    contact = t[np.argmax(free >= S)]
    release = t[edges[0] + 1 + np.argmax(swing[edges[0] + 1 :] < S)]
    assert abs(t_contact - contact) <= 0.011, (t_contact, contact)
    assert abs(t_release - release) <= 0.011, (t_release, release)
    assert np.abs(y[t > t_release]).max() < S


def test_slack_rope_frees_its_cylinder():
    # A stiff circuit (c = 1e7 N s/m) transmits c xi v of imbalance: rope 2 goes slack. Its
    # cylinder is then free: the pressure drives it against the damper alone, c y_2' = A p,
    # while the tight rope 1 carries T_1 = A p - c y_1' = 2 c y_2' (y_1' = -y_2').
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=0.5, damping=1e7))
    res, t, _, _ = _run(P, xi=0.015)
    y, T, slack = np.asarray(res.equaliser_stroke), np.asarray(res.tension_bottom), np.asarray(res.slack)
    assert bool(np.all(res.valid)) and slack[:, 1].any() and not slack[:, 0].any()
    assert np.abs(y.sum(axis=1)).max() < 1e-16
    ydot = np.gradient(y[:, 1], t)
    free = slack[:, 1] & np.roll(slack[:, 1], 2) & np.roll(slack[:, 1], -2)  # inside slack episodes
    assert free.sum() > 10
    np.testing.assert_allclose(2 * 1e7 * ydot[free], T[free, 0], rtol=0.05)


def _energy(params, n_steps=1000):
    dev = jh.DriveDeviation(kappa_s=1e-3, lobes=1.0, alpha=jnp.array([0.5, -0.3]))  # e_1 != e_2, fixed
    profile = jh.ConstantLength(length=300.0, duration=1.0)
    cfg = jh.SolverConfig(n_elements=3, dt=1e-3, slack="off", initial="zero")
    Q, V, _, system = vf.trajectory(params, profile, dev, cfg, n_steps)
    E = np.asarray(jax.vmap(lambda q, v: vf.energy(system, q, v))(Q, V))
    D = np.asarray(jax.vmap(lambda a, b: vf.dissipation(system, a, b, cfg.dt))(V[:-1], V[1:]))
    kinetic = np.asarray(jax.vmap(lambda v: 0.5 * v @ (system.M @ v))(V))
    layout = Layout(2, 3, 2)
    y = np.asarray(Q[:, layout.piston(np.arange(2))])
    return E, D, kinetic, y, Q


def test_energy_conserved_without_damping_and_decay_equals_dissipation():
    qb = float(PAPER.Qb[0])
    plain = jh.HoistParams.paper(
        zeta_u=0.0, zeta_th=0.0, c_c=0.0, Qc=qb, equaliser=jh.Equaliser(stroke=0.5, damping=0.0)
    )
    E, D, kinetic, y, _ = _energy(plain)
    assert kinetic.max() > 10.0 and np.abs(y).max() > 1e-4  # the pistons move (mm), far from the stops
    assert np.all(D == 0.0)
    assert np.abs(E - E[0]).max() < 1e-10 * kinetic.max()
    damped = plain.replace(zeta_u=1.3e-4, zeta_th=1.3e-4, c_c=6.7e4, equaliser=jh.Equaliser(stroke=0.5))
    E, D, kinetic, _, _ = _energy(damped)
    assert D.sum() > 1.0 and np.all(D >= -1e-15)
    assert np.abs(np.cumsum(E[1:] - E[:-1] + D)).max() < 1e-10 * D.sum()


def test_compressible_circuit_conserves_energy_with_its_oil_spring():
    qb = float(PAPER.Qb[0])
    k_h = 2e7  # N/m: the oil against a common piston displacement
    P = jh.HoistParams.paper(
        zeta_u=0.0, zeta_th=0.0, c_c=0.0, Qc=qb, equaliser=jh.Equaliser(stroke=0.5, damping=0.0, circuit_stiffness=k_h)
    )
    E, _, kinetic, y, _ = _energy(P)
    A = np.asarray(P.equaliser.area)
    b = float(eqm.extra_targets(P)[0])
    c_v = float(eqm.volume_compliance(P))
    spring = 0.5 * (y @ A - b) ** 2 / c_v  # the oil's energy, (sum A y - b)^2 / (2 c_v)
    total = E + spring
    assert np.abs(y @ A).max() > 1e-9  # the circuit does breathe
    # A restart (here t = 0) gives a compliant row's force at Q to O(beta dt^2) of its rate
    # (jaxhoist.newmark.consistent_acceleration): the first step carries that (1.5e-7 J); every
    # later step conserves the energy with the oil spring to round-off.
    assert np.abs(total[1] - total[0]) < 1e-8 * kinetic.max()
    assert np.abs(total[1:] - total[1]).max() < 1e-10 * kinetic.max()


def test_structured_solve_matches_dense_with_equaliser_rows():
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=0.1, area=[0.012, 0.008], circuit_stiffness=3e7))
    layout = Layout(2, 3, 2)
    G = cons.matrix(P, layout)
    assert G.shape == (11, layout.size)
    rng = np.random.default_rng(0)
    system = assemble(P, 300.0, 10.0, 0.5, 3)
    A = step_matrix(system, 1e-3, 0.25, 0.5)
    rhs = jnp.asarray(rng.normal(size=layout.size) * 1e3)
    b = jnp.asarray(rng.normal(size=11) * 1e-3)
    w = jnp.array([1, 1, 1, 1, 1.0, 0.3, 1, 1, 0.5, 1, 0])  # a compliant link, the compliant volume row, one stop
    comp = jnp.asarray(rng.uniform(0.5, 2.0, size=11)) * jnp.where(jnp.arange(11) == 8, 1e-9, 1e-6)
    rows = cons.ConstraintRows(G, b, w, comp)
    solve = jax.jit(solve_kkt)
    xs, ls = solve(A, rhs, rows)
    xd, ld = solve(A.dense(), rhs, rows)
    np.testing.assert_allclose(np.asarray(xs), np.asarray(xd), rtol=1e-9, atol=1e-12 * float(jnp.abs(xd).max()))
    np.testing.assert_allclose(np.asarray(ls), np.asarray(ld), rtol=1e-8, atol=1e-9 * float(jnp.abs(ld).max()))
    # The static start: K alone has no stiffness on the pistons (a singular Schur block), the
    # exact volume row makes the bordered system regular.
    K = system.K
    rows = cons.ConstraintRows(G, b, jnp.array([1, 1, 1, 1, 1.0, 1, 1, 1, 1, 0, 0]), jnp.ones(11))
    incompressible = PAPER.replace(equaliser=jh.Equaliser(stroke=0.1))
    G0 = cons.matrix(incompressible, layout)
    K0 = assemble(incompressible, 30.0, 0.0, 0.0, 3).K
    rows0 = rows._replace(G=G0)
    xs, _ = solve(K0, rhs, rows0)
    xd, _ = solve(K0.dense(), rhs, rows0)
    assert float(jnp.abs(xs - xd).max()) < 1e-10 * float(jnp.abs(xd).max())
    assert K.conv.shape == (5, 5)


@pytest.mark.slow
def test_without_equaliser_identical_to_the_snapshot():
    # tests/data/no_equaliser_reference.npz: written by the code before the equaliser existed
    # (main at commit 27da32e). Bit-identical on the machine that wrote it, with the program of
    # that commit; the tolerance allows another CPU's rounding and that of today's program,
    # which leaves out the (never taken) split branch of steps that contain a jump of a(t):
    # see below.
    ref = np.load(Path(__file__).parent / "data" / "no_equaliser_reference.npz")
    cfg = jh.SolverConfig(n_elements=3, dt=2e-3, t_end=2.0, record_every=5)
    res = jh.simulate(PAPER, PROFILE, jh.DriveDeviation.paper(xi=0.0015), cfg)
    assert res.equaliser_stroke is None
    for name in ref.files:
        got = np.asarray(getattr(res, name))
        if name == "constraint_residual":  # round-off itself (~1e-17 m): only its size carries over
            assert got.max() < 1e-15
            continue
        # Measured: 1.5e-13 relative on the tensions, 2e-11 of its peak on the conveyance's
        # acceleration (a second derivative).
        atol = 1e-10 * np.abs(ref[name]).max()
        np.testing.assert_allclose(got, ref[name], rtol=1e-10, atol=atol, err_msg=name)


def test_equaliser_validation_and_params():
    eq = jh.Equaliser(stroke=0.1)
    P = PAPER.replace(equaliser=eq)
    assert P.equaliser.area.shape == (2,) and P.equaliser.circuit_stiffness is None
    assert P.to_dict()["equaliser"] == {
        "stroke": [0.1, 0.1],
        "area": [0.01, 0.01],
        "damping": [1e5, 1e5],
        "piston_mass": [100.0, 100.0],
    }
    assert "equaliser" not in PAPER.to_dict()
    for kwargs, match in (
        ({"stroke": -0.1}, "stroke"),
        ({"stroke": 0.1, "area": 0.0}, "area"),
        ({"stroke": 0.1, "damping": -1.0}, "damping"),
        ({"stroke": 0.1, "piston_mass": 0.0}, "piston_mass"),
        ({"stroke": 0.1, "circuit_stiffness": -1.0}, "circuit_stiffness"),
    ):
        with pytest.raises(ValueError, match=match):
            jh.Equaliser(**kwargs)
    with pytest.raises(ValueError, match="3 values but the hoist has 2"):
        PAPER.replace(equaliser=jh.Equaliser(stroke=0.1, area=[0.01, 0.01, 0.01]))
    with pytest.raises(TypeError, match="Equaliser"):
        PAPER.replace(equaliser={"stroke": 0.1})
    np.testing.assert_allclose(float(eqm.circuit_stiffness_of(1.5e9, 0.01, [0.01, 0.01])), 1.5e9 * 4e-4 / 0.01)


def test_casefile_round_trip_with_equaliser(tmp_path):
    from jaxhoist import casefile

    case = casefile.paper_case()
    case["equaliser"] = {"stroke": 0.05, "area": [0.012, 0.008], "circuit_stiffness": 2e7}
    path = tmp_path / "case.toml"
    path.write_text(casefile.to_toml(case))
    assert "[equaliser]" in path.read_text()
    params, _, _, _ = casefile.build(casefile.load(path))
    np.testing.assert_array_equal(np.asarray(params.equaliser.area), [0.012, 0.008])
    assert float(params.equaliser.circuit_stiffness) == 2e7
    params, _, _, _ = casefile.build(casefile.paper_case())
    assert params.equaliser is None
    with pytest.raises(casefile.CaseError, match=r"equaliser\.strok"):
        casefile.check({"equaliser": {"strok": 0.1}})


def test_natural_frequencies_gain_the_equalising_mode():
    # Incompressible: k - 1 more DOFs than the rigid hoist (k pistons, one volume row). The new
    # mode is the ropes stretching against each other with their ends (nearly) free: the
    # fixed-free rope's fundamental sqrt(Qa / rho) / (4 l) = 3.247 Hz at 300 m (the 100 kg
    # pistons against 3.45 t of rope, n = 3 elements: within 1 %); no rigid mode is near it.
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=0.1))
    rigid = np.asarray(jh.natural_frequencies(PAPER, 300.0, 3))
    eq = np.asarray(jh.natural_frequencies(P, 300.0, 3))
    assert eq.shape[0] == rigid.shape[0] + 1 and np.all(np.isfinite(eq))
    f_free = np.sqrt(QA / float(PAPER.rho[0])) / (4 * 300.0)
    assert np.abs(eq - f_free).min() < 0.01 * f_free
    assert np.abs(rigid - f_free).min() > 0.2 * f_free


@pytest.mark.slow
def test_sweep_and_gradient_over_equaliser_fields():
    # One vmapped call over two dampings equals the single runs; d(T_1 - T_2)/dc = xi v (the
    # damper's quasi-static imbalance) by forward-mode differentiation through the run.
    cs = jnp.array([5e4, 2e5])
    batch = jax.vmap(lambda c: PAPER.replace(equaliser=jh.Equaliser(stroke=0.5, damping=c)))(cs)
    res = jh.sweep(batch, PROFILE, jh.DriveDeviation.paper(xi=XI, kappa_s=0.0), CFG)
    for i, c in enumerate(np.asarray(cs)):
        one, *_ = _run(PAPER.replace(equaliser=jh.Equaliser(stroke=0.5, damping=float(c))))
        np.testing.assert_allclose(
            np.asarray(res.equaliser_stroke[i]), np.asarray(one.equaliser_stroke), rtol=1e-9, atol=1e-15
        )

    def imbalance(c):
        r = jh.simulate(
            PAPER.replace(equaliser=jh.Equaliser(stroke=0.5, damping=c)),
            PROFILE,
            jh.DriveDeviation.paper(xi=XI, kappa_s=0.0),
            CFG,
        )
        return r.tension_bottom[-1, 0] - r.tension_bottom[-1, 1]

    _, slope = jax.jvp(imbalance, (jnp.float64(1e5),), (jnp.float64(1.0),))
    v_end = float(PROFILE.kinematics(4.0)[1])
    np.testing.assert_allclose(float(slope), XI * v_end, rtol=0.02)  # N per N s/m
    h = 1e3
    fd = (float(imbalance(1e5 + h)) - float(imbalance(1e5 - h))) / (2 * h)
    np.testing.assert_allclose(float(slope), fd, rtol=1e-6)


@pytest.mark.slow
def test_three_ropes_equalise_to_the_mean_deviation():
    # k = 3, equal areas, xi on rope 2 only: y_i = e_i - mean(e) (less the damper's lag).
    P = jh.HoistParams.paper(n_ropes=3, equaliser=jh.Equaliser(stroke=0.5))
    res = jh.simulate(P, PROFILE, jh.DriveDeviation.paper(xi=XI, kappa_s=0.0, n_ropes=3), CFG)
    t, l = np.asarray(res.t), np.asarray(res.length)
    y, T = np.asarray(res.equaliser_stroke), np.asarray(res.tension_bottom)
    e = XI * (l - L0)
    closed = np.stack([-e / 3, 2 * e / 3, -e / 3], axis=1)
    late = t >= 1.0
    assert np.abs(y.sum(axis=1)).max() < 1e-17
    assert np.abs(y - closed)[late].max() < 0.03 * e[-1]
    # Tensions equal but for the dampers: T_i - mean T = -c (y_i' - mean y') = -c xi v (-1/3, 2/3, -1/3).
    v = np.asarray(PROFILE.kinematics(res.t)[1])
    damper = -C * XI * v[:, None] * np.array([-1.0, 2.0, -1.0]) / 3
    assert np.abs(T - T.mean(axis=1, keepdims=True) - damper)[late].max() < 30.0  # N; the damper: up to 270 N


@pytest.mark.slow
def test_stroke_design_matches_closed_form():
    from jaxhoist import design, stroke_design

    S = 2e-3
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=S))
    cfg = design.DESIGN_CONFIG.replace(n_elements=3, dt=2e-3, t_end=4.0, record_every=5)
    tol = stroke_design.max_stroke_xi(P, config=cfg)
    l_end, v_end = (float(x) for x in PROFILE.kinematics(4.0)[:2])
    per_xi = (l_end - L0) / 2 - C * v_end * l_end / (2 * QA)  # y_2 per unit xi at the end (largest)
    np.testing.assert_allclose(tol.xi, S / per_xi, rtol=2e-3)
    assert tol.feasible and tol.iterations <= 4
    # The imbalance limit with the equaliser: small until the stop, then the rigid model's.
    imb = design.max_tolerable_xi(0.05, params=P, config=cfg, settle=1.0)
    rigid = design.max_tolerable_xi(0.05, params=PAPER, config=cfg, settle=1.0)
    assert imb.xi > rigid.xi > 0


@pytest.mark.slow
def test_cli_simulate_with_equaliser_and_from_round_trip(tmp_path):
    # Also composes the equaliser with the smooth contact, generalized-alpha and interval means:
    # a 0.2 mm stroke is reached at t = 0.9 s (an impact and restarts under the smooth law).
    from jaxhoist.cli import main

    out, again = tmp_path / "a.npz", tmp_path / "b.npz"
    args = [
        "simulate",
        "--equaliser-stroke",
        "0.0002",
        "--equaliser-damping",
        "2e5",
        "--t-end",
        "1.2",
        "--n-elements",
        "2",
        "--dt",
        "2e-3",
        "--slack",
        "smooth",
        "--integrator",
        "generalized_alpha",
        "--rho-inf",
        "0.9",
        "--record",
        "mean",
        "--quiet",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert main(["simulate", "--from", str(out), "--quiet", "--out", str(again)]) == 0
    a, b = np.load(out), np.load(again)
    y = a["equaliser_stroke"]
    assert y.shape == (61, 2) and np.abs(y).max() <= 2e-4 * (1 + 1e-12)
    assert np.isclose(np.abs(y[-1]), 2e-4, rtol=1e-9).all()  # on the stops (an interval mean at the stop)
    np.testing.assert_array_equal(y, b["equaliser_stroke"])
    assert main(["simulate", "--equaliser-damping", "2e5", "--t-end", "1", "--out", str(tmp_path / "c.npz")]) == 2


@pytest.mark.slow
def test_allocate_tolerances_respects_the_stroke():
    # With an equaliser a drum must also stay within the stroke: a 1 mm stroke binds long
    # before the 10 % imbalance does, and the allocation's superposed strokes are exact (no
    # stop is reached at the allocated tolerances' 95th percentile; the verification runs
    # the full model, stops included).
    from jaxhoist import design

    cfg = design.DESIGN_CONFIG.replace(n_elements=3, dt=2e-3, t_end=4.0, record_every=5)
    P = PAPER.replace(equaliser=jh.Equaliser(stroke=1e-3))
    # One basis for the allocation and the fresh sample, in the verification's program.
    basis = design.basis_responses(P, PROFILE, cfg, chunk=design.verification_chunk(3))
    alloc = design.allocate_tolerances(
        0.10, samples=64, params=P, config=cfg, steps=100, verify=3, settle=1.0, basis=basis
    )
    rng = np.random.default_rng(1)  # a fresh sample of drums: xi ~ U(-t, t), kappa ~ U(0, t), alpha ~ U(0, 2 pi)
    draws = tuple(
        jnp.asarray(x)
        for x in (rng.uniform(-1, 1, (400, 2)), rng.uniform(0, 1, (400, 2)), rng.uniform(0, 2 * np.pi, (400, 2)))
    )
    both, _ = design.sample_p95(basis, alloc.t_xi, alloc.t_kappa, draws, 1.0, smooth=False, stroke=1e-3, limit=0.10)
    alone, _ = design.sample_p95(basis, alloc.t_xi, alloc.t_kappa, draws, 1.0, smooth=False)
    assert alloc.p95 <= 0.10 + 1e-9
    assert float(both) == pytest.approx(0.10, rel=0.15)  # the fresh drums meet it too (P95 of a 64-drum design)
    assert float(alone) < 0.5 * float(both)  # the stroke binds, not the imbalance
    assert alloc.verify_p95 is not None and alloc.verify_max_abs_error < 0.02
