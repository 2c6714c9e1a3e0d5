"""Lowering profile and drive deviation (values and exact derivatives)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh


def test_paper_profile_shape():
    p = jh.TrapezoidalProfile()
    np.testing.assert_allclose(float(p.duration), 112.0, rtol=1e-14)
    t = jnp.array([0.0, 8.0, 16.0, 56.0, 104.0, 112.0])
    l, v, a = p.kinematics(t)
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
    dev = jh.DriveDeviation(kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=jnp.array([0.2, -1.0]),
                            xi=jnp.array([0.0, 1e-3]))
    R = 2.5

    def e_of_t(t):
        l, v, a = prof.kinematics(t)
        return dev.displacement(l, v, a, prof.l0, R)[0]

    for t in (3.0, 40.0, 100.0):
        l, v, a = prof.kinematics(t)
        e, de, dde = dev.displacement(l, v, a, prof.l0, R)
        np.testing.assert_allclose(np.asarray(jax.jacfwd(e_of_t)(t)), np.asarray(de), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.asarray(jax.jacfwd(jax.jacfwd(e_of_t))(t)), np.asarray(dde), rtol=1e-10, atol=1e-14)


def test_paper_deviation_and_broadcast():
    d = jh.DriveDeviation.paper(xi=0.001)
    np.testing.assert_allclose(np.asarray(d.xi), [0.0, 1e-3])
    np.testing.assert_allclose(np.asarray(d.lobes), [1.0, 2.0])
    with pytest.raises(ValueError, match="xi"):
        jh.DriveDeviation(xi=[0.0, 1e-3, 2e-3]).for_ropes(2)
    with pytest.raises(ValueError, match="lobes"):
        jh.DriveDeviation(lobes=1.5)
