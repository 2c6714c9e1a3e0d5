"""Element integrals A1-A17: closed forms and an independent high-order quadrature."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist
from jaxhoist.elements import all_integrals, rope_element_matrices, shape

N_EL = 4


def test_closed_forms_at_rest():
    l, n = 313.2, 5
    A = all_integrals(l, 0.0, 0.0, n)
    h = l / n
    A1 = h / 30 * np.array([[4, 2, -1], [2, 16, 2], [-1, 2, 4]])
    A4 = 1 / (3 * h) * np.array([[7, -8, 1], [-8, 16, -8], [1, -8, 7]])
    A8 = h * np.array([1 / 6, 2 / 3, 1 / 6])
    for j in range(n):
        np.testing.assert_allclose(A.A1[j], A1, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(A.A4[j], A4, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(A.A8[j], A8, rtol=1e-13)
        np.testing.assert_allclose(A.A9[j], [-1.0, 0.0, 1.0], atol=1e-13)
        # integration by parts: int x N_x^T dx = [x N^T] - int N^T dx
        xa, xb = j * h, (j + 1) * h
        np.testing.assert_allclose(A.A15[j], np.array([-xa, 0.0, xb]) - A8, rtol=1e-12, atol=1e-9)
        for name in ("A3", "A5", "A6", "A7", "A12"):  # all carry a factor v or a
            np.testing.assert_allclose(getattr(A, name)[j], 0.0, atol=1e-15)


def _independent(l, v, a, n, j, order=20):
    """A-integrals from shape functions written in physical (x, t), differentiated by autodiff.

    The length is l(tau) = l + v tau + a tau^2 / 2 around tau = 0; nothing here uses the
    analytic N_t, N_tx, N_tt of the package.
    """

    def N(x, tau):
        lt = l + v * tau + 0.5 * a * tau**2
        return shape(n * x / lt - j)[0]

    Nx = jax.jacfwd(N, 0)
    Nt = jax.jacfwd(N, 1)
    Nxx = jax.jacfwd(Nx, 0)
    Ntx = jax.jacfwd(Nt, 0)
    Ntt = jax.jacfwd(Nt, 1)
    xg, wg = np.polynomial.legendre.leggauss(order)
    xa, xb = j * l / n, (j + 1) * l / n
    xs = 0.5 * (xb - xa) * (xg + 1) + xa
    ws = 0.5 * (xb - xa) * wg
    out = dict.fromkeys(("A1", "A2", "A3", "A4", "A5", "A6", "A7", "A8", "A9", "A14", "A15", "A16", "A17"), 0.0)
    for x, w in zip(xs, ws):
        n0, nx, nt, nxx, ntx, ntt = (np.asarray(f(x, 0.0)) for f in (N, Nx, Nt, Nxx, Ntx, Ntt))
        o = np.outer
        for k, val in (
            ("A1", o(n0, n0)),
            ("A2", o(nx, n0)),
            ("A3", o(n0, nt)),
            ("A4", o(nx, nx)),
            ("A5", o(nx, nt)),
            ("A6", o(n0, ntt)),
            ("A7", o(n0, ntx)),
            ("A8", n0),
            ("A9", nx),
            ("A14", o(n0, nxx)),
            ("A15", x * nx),
            ("A16", o(nx, ntx)),
            ("A17", o(nx, nxx)),
        ):
            out[k] = out[k] + w * val
    n1, nx1, nt1 = (np.asarray(f(xb, 0.0)) for f in (N, Nx, Nt))
    out.update(A10=n1, A11=np.outer(n1, n1), A12=np.outer(n1, nt1), A13=np.outer(n1, nx1))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_against_independent_high_order_quadrature(seed):
    rng = np.random.default_rng(seed)
    l, v, a = rng.uniform(30, 1600), rng.uniform(-20, 20), rng.uniform(-2, 2)
    A = all_integrals(l, v, a, N_EL)
    for j in range(N_EL):
        ref = _independent(l, v, a, N_EL, j)
        for name, val in ref.items():
            got = np.asarray(getattr(A, name)[j])
            scale = np.max(np.abs(val)) + 1e-300
            np.testing.assert_allclose(got, val, rtol=0, atol=1e-11 * scale, err_msg=name)


def test_matrices_vmapped_over_ropes_and_elements():
    p = jaxhoist.HoistParams.paper(n_ropes=3).replace(Qa=jnp.array([1.7e8, 1.8e8, 1.9e8]))
    el = rope_element_matrices(p, 400.0, 10.0, 0.5, 6)
    assert el.stiffness.shape == (3, 6, 6, 6) and el.load.shape == (3, 6, 6)
    # The elastic part Qa A4 scales with the rope's Qa: at v = a = 0 with Qb = Qc = 0.
    p0 = p.replace(Qb=0.0, Qc=0.0)
    el0 = rope_element_matrices(p0, 400.0, 0.0, 0.0, 6)
    ratio = el0.stiffness[:, 2, 0, 0] / el0.stiffness[0, 2, 0, 0]
    np.testing.assert_allclose(ratio, np.asarray(p.Qa) / 1.7e8, rtol=1e-12)
