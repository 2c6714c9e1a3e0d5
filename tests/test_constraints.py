"""Constraint matrix, blended rows and the impact projection."""
import jax.numpy as jnp
import numpy as np

import jaxhoist as jh
from jaxhoist import constraints as cons
from jaxhoist.assembly import Layout, assemble, combine

P = jh.HoistParams.paper()
LAY = Layout(2, 4)


def _system():
    return assemble(P, 300.0, 12.0, 0.5, LAY.n)


def test_masked_row_is_inactive():
    sys_ = _system()
    G = cons.matrix(P, LAY)
    rng = np.random.default_rng(0)
    rhs = jnp.asarray(rng.normal(size=LAY.size))
    r = jnp.asarray(rng.normal(size=4 * LAY.k))
    w = cons.row_weights(jnp.array([1.0, 0.0]))
    x, lam = cons.solve_kkt(sys_.M, rhs, G, w, jnp.ones(4 * LAY.k), r)
    assert float(lam[2 * LAY.k + 1]) == 0.0  # rope 2's attachment carries nothing
    active = np.asarray(w) > 0.5
    np.testing.assert_allclose(np.asarray(G @ x)[active], np.asarray(r)[active], atol=1e-12)
    np.testing.assert_allclose(np.asarray(sys_.M @ x - G.T @ lam), np.asarray(rhs), atol=1e-9)


def test_compliant_row_is_a_spring():
    sys_ = _system()
    G = cons.matrix(P, LAY)
    m, s = 0.8, 1e6
    w = cons.row_weights(jnp.array([m, 1.0]))
    comp = jnp.ones(4 * LAY.k).at[2 * LAY.k].set(1.0 / s)
    rng = np.random.default_rng(1)
    x, lam = cons.solve_kkt(sys_.K, jnp.asarray(rng.normal(size=LAY.size)) * 1e3, G, w, comp, jnp.zeros(4 * LAY.k))
    g = float((G @ x)[2 * LAY.k])
    np.testing.assert_allclose(float(lam[2 * LAY.k]), -s * m / (1 - m) * g, rtol=1e-9)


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
    V1, mu = cons.project(M, G, w_att, V, jnp.zeros(4 * LAY.k))
    np.testing.assert_allclose(float(r @ M @ V1), p0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(G @ V1)[2 * LAY.k:], 0.0, atol=1e-12)
    # With the prescribed upper ends too, the change is exactly the upper-end impulses.
    w_all = jnp.ones(4 * LAY.k)
    V2, mu2 = cons.project(M, G, w_all, V, jnp.zeros(4 * LAY.k))
    np.testing.assert_allclose(float(r @ M @ V2) - p0, float(mu2[: LAY.k].sum()), rtol=1e-10)
    # The projection is the mass-metric closest point: the kinetic energy does not grow.
    assert float(V2 @ M @ V2) <= float(V @ M @ V)
    # The structured solver (used in the time loop) gives the same projection.
    V3, mu3 = cons.project(sys_.M, G, w_all, V, jnp.zeros(4 * LAY.k))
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
        # K alone is singular with a rope detached (u_c has no guide stiffness): keep it attached.
        for mat, m in ((A, mask.at[0].set(0.0)), (sys_.M, mask.at[0].set(0.0)), (sys_.K, mask)):
            w = cons.row_weights(m)
            x1, l1 = cons.solve_kkt(mat, rhs, G, w, comp, r)
            x2, l2 = cons.solve_kkt(mat.dense(), rhs, G, w, comp, r)
            np.testing.assert_allclose(np.asarray(x1), np.asarray(x2), rtol=1e-9, atol=1e-12 * np.abs(x2).max())
            np.testing.assert_allclose(np.asarray(l1), np.asarray(l2), rtol=1e-9, atol=1e-9 * np.abs(l2).max())
