"""Block Thomas algorithm: 4x4 inverses and block-tridiagonal solves against dense LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import constraints as cons
from jaxhoist import kkt
from jaxhoist.assembly import Layout, assemble, combine
from jaxhoist.thomas import inverse4, thomas_end_response, thomas_factor, thomas_solve


def _entries_major(x):
    """``(batch, ..., p, q)`` -> ``(..., p, q, batch)``."""
    return jnp.moveaxis(jnp.asarray(x), 0, -1)


def test_inverse4_against_numpy():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(50, 4, 4)) + 6 * np.eye(4)  # leading 2x2 blocks safely regular
    inv = np.moveaxis(np.asarray(inverse4(_entries_major(A))), -1, 0)
    np.testing.assert_allclose(inv, np.linalg.inv(A), rtol=1e-12, atol=1e-14)


def _random_chain(m, seed, batch=3, s=4):
    """A diagonally dominant block-tridiagonal chain: L, D, U ``(batch, m, s, s)`` and its
    dense matrix ``(batch, m s, m s)``."""
    rng = np.random.default_rng(seed)
    D = rng.normal(size=(batch, m, s, s)) + 8 * np.eye(s)
    L, U = rng.normal(size=(batch, m, s, s)), rng.normal(size=(batch, m, s, s))
    L[:, 0] = 0
    U[:, -1] = 0
    dense = np.zeros((batch, m * s, m * s))
    for j in range(m):
        dense[:, j * s : (j + 1) * s, j * s : (j + 1) * s] = D[:, j]
        if j > 0:
            dense[:, j * s : (j + 1) * s, (j - 1) * s : j * s] = L[:, j]
        if j < m - 1:
            dense[:, j * s : (j + 1) * s, (j + 1) * s : (j + 2) * s] = U[:, j]
    return L, D, U, dense


@pytest.mark.parametrize("m", [1, 2, 3, 5, 8, 13])
@pytest.mark.parametrize("unroll", [False, True])
def test_thomas_solve_against_dense(m, unroll):
    L, D, U, dense = _random_chain(m, m)
    batch, r = 3, 2
    B = np.random.default_rng(100 + m).normal(size=(batch, m, 4, r))
    fac = thomas_factor(*(_entries_major(a) for a in (L, D, U)), unroll=unroll)
    X = np.moveaxis(np.asarray(thomas_solve(fac, _entries_major(B))), -1, 0)
    ref = np.linalg.solve(dense, B.reshape(batch, m * 4, r)).reshape(batch, m, 4, r)
    np.testing.assert_allclose(X, ref, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("m", [1, 2, 5, 13])
@pytest.mark.parametrize("unroll", [False, True])
def test_thomas_end_response_is_the_last_columns_of_the_inverse(m, unroll):
    L, D, U, dense = _random_chain(m, 7 * m)
    fac = thomas_factor(*(_entries_major(a) for a in (L, D, U)), unroll=unroll)
    Z = np.moveaxis(np.asarray(thomas_end_response(fac, unroll)), -1, 0)  # (batch, m, 4, 2)
    ref = np.linalg.inv(dense)[:, :, -2:].reshape(3, m, 4, 2)
    np.testing.assert_allclose(Z, ref, rtol=1e-12, atol=1e-13)


def test_kkt_factor_thomas_and_cyclic_agree(monkeypatch):
    # The same step matrix factored both ways (the dispatch bound moved below n), each
    # against the dense pivoted LU of the whole saddle-point system.
    p, n, dt = jh.HoistParams.paper(), 6, 1e-3
    sys_ = assemble(p, 400.0, 10.0, 0.4, n)
    A = combine((1.0, sys_.M), (0.5 * dt, sys_.C), (0.25 * dt**2, sys_.K))
    G = cons.matrix(p, Layout(2, n))
    rhs = jnp.asarray(np.random.default_rng(1).normal(size=G.shape[1])) * 1e3
    rows = cons.ConstraintRows(G, jnp.zeros(8), jnp.ones(8), jnp.ones(8))
    solve = lambda: jax.jit(lambda A: kkt.solve_kkt(A, rhs, rows))(A)
    x_t, lam_t = solve()
    monkeypatch.setattr(kkt, "THOMAS_MAX", 0)
    x_c, lam_c = solve()
    x_d, lam_d = kkt.solve_kkt(A.dense(), rhs, rows)
    for x, lam in ((x_t, lam_t), (x_c, lam_c)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(x_d), rtol=1e-10, atol=1e-12 * float(jnp.abs(x_d).max()))
        np.testing.assert_allclose(np.asarray(lam), np.asarray(lam_d), rtol=1e-9)
