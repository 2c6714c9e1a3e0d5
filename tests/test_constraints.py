"""Constraint matrix and blended rows."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxhoist as jh
from jaxhoist import constraints as cons
from jaxhoist import kkt
from jaxhoist.assembly import Layout, assemble

# Jitted: eager dispatch of the many small ops of the structured solve is slow.
SOLVE = jax.jit(lambda A, rhs, G, w, comp, b: kkt.solve_kkt(A, rhs, cons.ConstraintRows(G, b, w, comp)))
PROJECT = jax.jit(kkt.project)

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
    x, lam = SOLVE(sys_.M, rhs, G, w, jnp.ones(4 * LAY.k), r)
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
    x, lam = SOLVE(sys_.K, jnp.asarray(rng.normal(size=LAY.size)) * 1e3, G, w, comp, jnp.zeros(4 * LAY.k))
    g = float((G @ x)[2 * LAY.k])
    np.testing.assert_allclose(float(lam[2 * LAY.k]), -s * m / (1 - m) * g, rtol=1e-9)
