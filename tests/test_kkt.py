"""Saddle-point solves: dense reference, structured elimination, impact projection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import constraints as cons
from jaxhoist import kkt
from jaxhoist.assembly import Layout, assemble, combine
from jaxhoist.tridiagonal import unrolled_sum

# Jitted: eager dispatch of the many small ops of the structured solve is slow.
SOLVE = jax.jit(lambda A, rhs, G, w, comp, b: kkt.solve_kkt(A, rhs, cons.ConstraintRows(G, b, w, comp)))
PROJECT = jax.jit(kkt.project)

P = jh.HoistParams.paper()
LAY = Layout(2, 4)


def _system():
    return assemble(P, 300.0, 12.0, 0.5, LAY.n)


def test_impact_projection_conserves_momentum():
    sys_ = _system()
    G = cons.matrix(P, LAY)
    rng = np.random.default_rng(2)
    V = jnp.asarray(rng.normal(size=LAY.size))
    # Rigid vertical translation of everything: all u DOFs and u_c.
    r = np.zeros(LAY.size)
    for i in range(LAY.k):
        r[LAY.u(i, np.arange(LAY.nodes))] = 1.0
    r[LAY.conveyance] = 1.0
    r = jnp.asarray(r)
    M = sys_.M.dense()
    p0 = float(r @ M @ V)
    # Attachment rows only (internal impulses): momentum exactly conserved.
    w_att = jnp.concatenate([jnp.zeros(2 * LAY.k), jnp.ones(2 * LAY.k)])
    V1, mu = PROJECT(M, G, w_att, V, jnp.zeros(4 * LAY.k))
    np.testing.assert_allclose(float(r @ M @ V1), p0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(G @ V1)[2 * LAY.k :], 0.0, atol=1e-12)
    # With the prescribed upper ends too, the change is exactly the upper-end impulses.
    w_all = jnp.ones(4 * LAY.k)
    V2, mu2 = PROJECT(M, G, w_all, V, jnp.zeros(4 * LAY.k))
    np.testing.assert_allclose(float(r @ M @ V2) - p0, float(mu2[: LAY.k].sum()), rtol=1e-10)
    # The projection is the mass-metric closest point: the kinetic energy does not grow.
    assert float(V2 @ M @ V2) <= float(V @ M @ V)
    # The structured solver (used in the time loop) gives the same projection.
    V3, mu3 = PROJECT(sys_.M, G, w_all, V, jnp.zeros(4 * LAY.k))
    np.testing.assert_allclose(np.asarray(V3), np.asarray(V2), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(mu3), np.asarray(mu2), rtol=1e-8, atol=1e-10)


def test_structured_solver_matches_dense_lu():
    rng = np.random.default_rng(3)
    for k, n in ((1, 1), (2, 5), (3, 4)):
        p = jh.HoistParams.paper(n_ropes=k)
        lay = Layout(k, n)
        sys_ = assemble(p, 250.0, 9.0, -0.7, n)
        A = combine((1.0, sys_.M), (5e-4, sys_.C), (2.5e-7, sys_.K))
        G = cons.matrix(p, lay)
        mask = jnp.asarray(rng.uniform(0.2, 1, size=k))
        comp = jnp.asarray(rng.uniform(0.5, 2.0, size=4 * k))
        rhs = jnp.asarray(rng.normal(size=lay.size)) * 1e3
        r = jnp.asarray(rng.normal(size=4 * k))
        # The time loop solves with M + gamma dt C + beta dt^2 K (A) or M (impacts, restarts);
        # K alone (the static start) goes to the dense pivoted LU.
        for mat in (A, sys_.M):
            w = cons.row_weights(mask.at[0].set(0.0))
            x1, l1 = SOLVE(mat, rhs, G, w, comp, r)
            x2, l2 = SOLVE(mat.dense(), rhs, G, w, comp, r)
            np.testing.assert_allclose(np.asarray(x1), np.asarray(x2), rtol=1e-9, atol=1e-12 * np.abs(x2).max())
            np.testing.assert_allclose(np.asarray(l1), np.asarray(l2), rtol=1e-9, atol=1e-9 * np.abs(l2).max())


@pytest.mark.parametrize("n", [10, 20])  # block Thomas, cyclic reduction
def test_structured_solver_residual_when_stiffness_dominates(n):
    # Short elements and a long step make beta dt^2 K ~ 30 x M: the unpivoted eliminations
    # must still solve to a small residual (measured 4e-12; dense LU 9e-16).
    p = jh.HoistParams.paper()
    dt = 1e-2
    sys_ = assemble(p, 30.0, 0.0, 0.0, n)
    A = combine((1.0, sys_.M), (0.5 * dt, sys_.C), (0.25 * dt**2, sys_.K))
    G = cons.matrix(p, Layout(2, n))
    rhs = sys_.F + jnp.asarray(np.random.default_rng(0).normal(size=G.shape[1])) * 100
    x, lam = SOLVE(A, rhs, G, jnp.ones(8), jnp.ones(8), jnp.zeros(8))
    res = A.dense() @ x - rhs - G.T @ lam
    assert float(jnp.abs(res).max()) < 1e-10 * float(jnp.abs(rhs).max())
    assert float(jnp.abs(G @ x).max()) < 1e-14 * float(jnp.abs(x).max())


@pytest.mark.parametrize("m", [1, 2, 3, 5, 8, 13])
def test_block_tridiagonal_solve_against_dense(m):
    # Random diagonally dominant block-tridiagonal systems of every parity of m (padding path).
    rng = np.random.default_rng(m)
    s, r = 4, 3
    D = rng.normal(size=(m, s, s)) + 8 * np.eye(s)
    L = rng.normal(size=(m, s, s))
    L[0] = 0
    U = rng.normal(size=(m, s, s))
    U[-1] = 0
    B = rng.normal(size=(m, s, r))
    dense = np.zeros((m * s, m * s))
    for j in range(m):
        dense[j * s : (j + 1) * s, j * s : (j + 1) * s] = D[j]
        if j > 0:
            dense[j * s : (j + 1) * s, (j - 1) * s : j * s] = L[j]
        if j < m - 1:
            dense[j * s : (j + 1) * s, (j + 1) * s : (j + 2) * s] = U[j]
    X = kkt.block_tridiagonal_solve(*(jnp.asarray(a) for a in (L, D, U, B)))
    ref = np.linalg.solve(dense, B.reshape(m * s, r)).reshape(m, s, r)
    np.testing.assert_allclose(np.asarray(X), ref, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("axis", [0, 2, -1, (0, 1), (1, -1)])
def test_unrolled_sum_equals_the_reduction(axis):
    x = np.random.default_rng(3).normal(size=(2, 3, 4))
    got = np.asarray(unrolled_sum(jnp.asarray(x), axis))
    np.testing.assert_allclose(got, x.sum(axis=axis), rtol=1e-14, atol=1e-15)
