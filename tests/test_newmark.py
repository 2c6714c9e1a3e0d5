"""Generalized-alpha (Chung-Hulbert) time stepping: spectrum, order, Newmark limit, damping."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import newmark as nm
from jaxhoist.constraints import ConstraintRows


def _sdof_amplification(omega_dt, co):
    """The 3x3 map (q, dt v, dt^2 a) -> next step of m x'' + k x = 0, from unit states through nm.step."""
    dt = 1.0
    system = (jnp.eye(1), jnp.zeros((1, 1)), jnp.array([[omega_dt**2]]), jnp.zeros(1))
    none = jnp.zeros(0)
    G = jnp.zeros((0, 1))
    cols = []
    for unit in np.eye(3):
        Q, V, A_alg = (jnp.array([x]) for x in unit)
        rows = ConstraintRows(G, none, none, none)
        A, _ = nm.consistent_acceleration(system, rows, none, Q, V, dt, co.beta_eff)  # true Q''
        new, _ = nm.step(system, rows, nm.Kinematics(Q, V, A, A_alg), dt, co)
        cols.append([float(new.Q[0]), float(new.V[0]), float(new.A_alg[0])])
    return np.array(cols).T


def _closed_form_radius(omega_dt, co):
    """Spectral radius from Chung-Hulbert's characteristic polynomial (undamped, z = amplification).

    ((1 - am) z + am)(z - 1)^2 + W^2 ((1 - af) z + af) ((1 - g) + g z + ((1/2 - b) + b z)(z - 1)) = 0.
    """
    am, af, b, g = co.alpha_m, co.alpha_f, co.beta, co.gamma
    P = np.poly1d
    z1 = P([1.0, -1.0])
    poly = P([1 - am, am]) * z1 * z1 + P([1 - af, af]) * (P([g, 1 - g]) + P([b, 0.5 - b]) * z1) * float(omega_dt**2)
    return np.abs(poly.roots).max()


def test_coefficients():
    co = nm.alpha_coefficients(1.0)
    assert (co.alpha_m, co.alpha_f, co.beta, co.gamma) == (0.5, 0.5, 0.25, 0.5)
    assert (co.beta_eff, co.gamma_eff) == (0.25, 0.5)
    co = nm.alpha_coefficients(0.5)
    np.testing.assert_allclose([co.alpha_m, co.alpha_f, co.gamma, co.beta], [0.0, 1 / 3, 5 / 6, (4 / 3) ** 2 / 4])
    assert nm.newmark_coefficients().is_newmark and not co.is_newmark
    with pytest.raises(ValueError, match="rho_inf"):
        nm.alpha_coefficients(1.5)
    with pytest.raises(ValueError, match="rho_inf"):
        jh.SolverConfig(integrator="generalized_alpha", rho_inf=-0.1)
    with pytest.raises(ValueError, match="integrator"):
        jh.SolverConfig(integrator="euler")


@pytest.mark.parametrize("rho_inf", [0.0, 0.5, 0.8, 1.0])
def test_spectral_radius_matches_chung_hulbert(rho_inf):
    co = nm.alpha_coefficients(rho_inf)
    for w in np.logspace(-3, 4, 15):
        r = np.abs(np.linalg.eigvals(_sdof_amplification(w, co))).max()
        assert abs(r - _closed_form_radius(w, co)) < 1e-6, (w, r)
    assert abs(np.abs(np.linalg.eigvals(_sdof_amplification(1e-3, co))).max() - 1.0) < 1e-9
    # At infinity all three roots are -rho_inf (a triple root: the radius approaches it like
    # (omega dt)^(-2/3), ~2e-3 off at omega dt = 1e4 in the closed form as well).
    r_inf = np.abs(np.linalg.eigvals(_sdof_amplification(1e6, co))).max()
    assert abs(r_inf - rho_inf) < 1e-3, r_inf
    assert abs(np.abs(np.linalg.eigvals(_sdof_amplification(1e4, co))).max() - rho_inf) < 3e-3


def _two_mass_problem(dt, co, t_end=5.0):
    """Two damped oscillators tied by q1 - q2 = b(t) = B sin(W t); error of q2 and q2' at t_end.

    Closed form: x = q2 obeys (m1 + m2) x'' + (c1 + c2) x' + (k1 + k2) x = -(m1 b'' + c1 b' + k1 b).
    """
    m1, m2, c1, c2, k1, k2, B, W = 1.0, 2.0, 0.1, 0.05, 4.0, 1.0, 0.3, 2.0
    x0, v0 = 0.2, -0.1
    m, c, k = m1 + m2, c1 + c2, k1 + k2
    Fhat = B * (-(m1 * W**2 - k1) * 1j - c1 * W)
    X = Fhat / (k - m * W**2 + 1j * c * W)
    wn = np.sqrt(k / m)
    z = c / (2 * m * wn)
    wd = wn * np.sqrt(1 - z**2)
    C1 = x0 - X.real
    C2 = (v0 - (1j * W * X).real + z * wn * C1) / wd

    def exact(t):
        e = np.exp(-z * wn * t)
        x = e * (C1 * np.cos(wd * t) + C2 * np.sin(wd * t)) + (X * np.exp(1j * W * t)).real
        v = (
            e * ((-z * wn * C1 + wd * C2) * np.cos(wd * t) + (-z * wn * C2 - wd * C1) * np.sin(wd * t))
            + (1j * W * X * np.exp(1j * W * t)).real
        )
        return x, v

    system = (jnp.diag(jnp.array([m1, m2])), jnp.diag(jnp.array([c1, c2])), jnp.diag(jnp.array([k1, k2])), jnp.zeros(2))
    G = jnp.array([[1.0, -1.0]])
    one = jnp.ones(1)
    b = lambda t: B * jnp.sin(W * t)[None]
    Q = jnp.array([x0 + B * np.sin(0.0), x0])
    V = jnp.array([v0 + B * W, v0])
    A, _ = nm.consistent_acceleration(
        system, ConstraintRows(G, b(0.0), one, one), -(W**2) * b(0.0), Q, V, dt, co.beta_eff
    )
    n = int(round(t_end / dt))

    @jax.jit
    def run(Q, V, A):
        def body(s, i):
            new, _ = nm.step(system, ConstraintRows(G, b((i + 1) * dt), one, one), nm.Kinematics(*s), dt, co)
            return tuple(new), None

        return jax.lax.scan(body, (Q, V, A, A), jnp.arange(n))[0]

    Q, V, _, _ = run(Q, V, A)
    x, v = exact(n * dt)
    assert abs(float(Q[0] - Q[1]) - float(b(n * dt)[0])) < 1e-13  # the constraint holds exactly
    return abs(float(Q[1]) - x), abs(float(V[1]) - v)


@pytest.mark.parametrize("rho_inf", [0.5, 0.8])
def test_second_order_with_a_constraint(rho_inf):
    co = nm.alpha_coefficients(rho_inf)
    errs = np.array([_two_mass_problem(dt, co) for dt in (0.02, 0.01, 0.005)])
    orders = np.log2(errs[:-1] / errs[1:])  # (2 refinements, q and v)
    assert np.all((orders > 1.9) & (orders < 2.1)), (errs, orders)


P = jh.HoistParams.paper()
PROFILE = jh.TrapezoidalProfile()
DEV = jh.DriveDeviation.paper(xi=0.0005)
SHORT = jh.SolverConfig(t_end=0.5, n_elements=3, record_every=1)


@pytest.fixture(scope="module")
def newmark_run():
    return jh.simulate(P, PROFILE, DEV, SHORT)


def test_rho_one_reproduces_newmark(newmark_run):
    ga = jh.simulate(P, PROFILE, DEV, SHORT.replace(integrator="generalized_alpha", rho_inf=1.0))
    for name in ("tension_bottom", "tension_top", "torque_top", "conveyance_disp", "conveyance_acc"):
        x, y = np.asarray(getattr(newmark_run, name)), np.asarray(getattr(ga, name))
        np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-12 * np.abs(x).max(), err_msg=name)


def test_dissipation_of_unresolved_modes(newmark_run):
    ga = jh.simulate(P, PROFILE, DEV, SHORT.replace(integrator="generalized_alpha", rho_inf=0.6))

    def high_band(res, f_min=180.0):
        # Spectrum of the step-to-step second difference (a high-pass) above f_min, i.e. the
        # rope modes with omega dt > 1.1 (fewer than ~6 steps per period).
        d2 = np.diff(np.asarray(res.tension_bottom), 2, axis=0)
        spec = np.abs(np.fft.rfft(d2 * np.hanning(d2.shape[0])[:, None], axis=0))
        f = np.fft.rfftfreq(d2.shape[0], SHORT.dt)
        return np.sqrt((spec[f >= f_min] ** 2).sum())

    ratio = high_band(ga) / high_band(newmark_run)
    assert ratio < 0.05, ratio  # measured ~0.01
    mean_nm = np.asarray(newmark_run.tension_bottom).mean(axis=0)
    mean_ga = np.asarray(ga.tension_bottom).mean(axis=0)
    assert np.abs(mean_ga - mean_nm).max() < 2.0, (mean_ga, mean_nm)  # N, of ~88 kN (measured 0.1 N)
    assert np.asarray(ga.constraint_residual).max() < 1e-12
