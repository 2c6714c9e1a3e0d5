"""Natural frequencies of the frozen system against closed-form frequency equations."""

import numpy as np
import pytest
from scipy.optimize import brentq

import jaxhoist as jh
from jaxhoist import modal


def _roots(fun, w_max, step=2e-3):
    ws = np.arange(1e-3, w_max, step)
    vals = fun(ws)
    idx = np.where(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    return [brentq(fun, ws[i], ws[i + 1], xtol=1e-14) for i in idx]


def closed_form_hz(p, l, w_max):
    """Rope(s) fixed at the top, attached to the guided conveyance, Qb = Qc = 0, k = 2.

    Symmetric longitudinal (u_c), antisymmetric longitudinal (phi_c, guides 4 k_c r2^2),
    symmetric torsional (theta_c, guides 8 k_c r1^2), antisymmetric torsional (fixed-fixed).
    """
    f = lambda name: float(np.asarray(getattr(p, name)).ravel()[0])
    rho, J, Qa, Qd = f("rho"), f("J"), f("Qa"), f("Qd")
    m_c, Jcx, Jcz, kc, r1, r2, d = (f(x) for x in ("m_c", "J_cx", "J_cz", "k_c", "r1", "r2", "d"))
    cu, ct = np.sqrt(Qa / rho), np.sqrt(Qd / J)
    bu, bt = (lambda w: w / cu), (lambda w: w / ct)
    eqs = [
        lambda w: -(w**2) * m_c * np.sin(bu(w) * l) + 2 * Qa * bu(w) * np.cos(bu(w) * l),
        lambda w: (4 * kc * r2**2 - w**2 * Jcz) * np.sin(bu(w) * l) + 0.5 * d**2 * Qa * bu(w) * np.cos(bu(w) * l),
        lambda w: (8 * kc * r1**2 - w**2 * Jcx) * np.sin(bt(w) * l) + 2 * Qd * bt(w) * np.cos(bt(w) * l),
    ]
    roots = [r for e in eqs for r in _roots(e, w_max)]
    roots += list(np.arange(1, int(w_max * l / (np.pi * ct)) + 1) * np.pi * ct / l)
    return np.sort(roots) / (2 * np.pi)


@pytest.mark.parametrize("length", [120.0, 900.0])
def test_decoupled_against_closed_form(length):
    p = jh.HoistParams.paper(Qb=0.0, Qc=0.0)
    count = 10
    fe = np.asarray(jh.natural_frequencies(p, length, n_elements=20, count=count))
    exact = closed_form_hz(p, length, w_max=2 * np.pi * fe[-1] * 1.5)[:count]
    rel = np.abs(fe - exact) / exact
    assert rel.max() < 1e-3, rel


def test_convergence_rate_is_fourth_order():
    # Quadratic elements: eigenvalue error O(h^4), so the frequency error falls ~16x per halving.
    p = jh.HoistParams.paper(Qb=0.0, Qc=0.0)
    l = 500.0
    exact = closed_form_hz(p, l, w_max=2 * np.pi * 30.0)
    errs = []
    for n in (3, 6, 12):
        fe = np.asarray(jh.natural_frequencies(p, l, n_elements=n))
        errs.append(abs(fe[7] - exact[7]) / exact[7])
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 3.5), (errs, rates)


def test_frequencies_fall_with_length_and_count_validation():
    p = jh.HoistParams.paper()
    f_short = np.asarray(jh.natural_frequencies(p, 100.0, count=3))
    f_long = np.asarray(jh.natural_frequencies(p, 1500.0, count=3))
    assert f_long[0] < f_short[0]
    with pytest.raises(ValueError, match="count"):
        jh.natural_frequencies(p, 100.0, count=0)


def test_mode_character_closed_form():
    # With Qb = Qc = 0 the twist problem (rope theta, theta_c) and the stretch problem (rope u,
    # u_c, phi_c) decouple exactly: no mode has both rope stretch and rope twist energy.
    p = jh.HoistParams.paper(Qb=0.0, Qc=0.0)
    md = jh.modes(p, 700.0, 4)
    frac = np.asarray(modal.mode_character(p, md.shapes, 700.0, 4))
    np.testing.assert_allclose(frac.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(np.minimum(frac[:, 0], frac[:, 1]) < 1e-9)
    assert (frac[:, 0] > 0.5).sum() > 5 and (frac[:, 1] > 0.5).sum() > 5
