"""Manufactured solutions and discrete energy: they tell a consistent formulation from the paper's.

MMS errors are nodal errors relative to the largest |u|, |theta| of the solution over a
0.02 s window (l = 30 m, moving at v0 with a0 = 1 m/s^2 when v0 != 0).
"""

import jax
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import verification as vf

QB = float(np.asarray(jh.HoistParams.paper().Qb)[0])
# Undamped, symmetric coupling (Qb = Qc): at v = 0 the paper's matrices equal the consistent ones.
P_PLAIN = jh.HoistParams.paper(zeta_u=0.0, zeta_th=0.0, Qc=QB)


def _orders(errors):
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def _time_study(params, formulation, v0):
    sol = vf.quadratic(v0=v0, a0=1.0 if v0 else 0.0)
    return [float(vf.manufactured_error(params, sol, formulation, 4, dt, 0.02).max) for dt in (4e-4, 2e-4, 1e-4)]


@pytest.mark.parametrize("v0", [0.0, 16.0])
def test_consistent_converges_at_second_order_in_dt(paper_params, v0):
    # Quadratic-in-x fields are exact in the element space: only Newmark's O(dt^2) error is left.
    errors = _time_study(paper_params, "consistent", v0)
    assert np.all((_orders(errors) > 1.9) & (_orders(errors) < 2.1)), errors
    assert errors[-1] < 5e-5


@pytest.mark.parametrize("v0", [0.0, 16.0])
def test_consistent_converges_in_n(paper_params, v0):
    # Nodal values of quadratic Lagrange elements: O(h^4) (superconvergence), dt small enough
    # (2e-5 s: Newmark's error ~1e-7) not to pollute n = 8.
    sol = vf.wave(v0=v0, a0=1.0 if v0 else 0.0)
    errors = [float(vf.manufactured_error(paper_params, sol, "consistent", n, 2e-5, 0.02).max) for n in (2, 4, 8)]
    assert np.all(_orders(errors) > 3.5), errors
    assert errors[-1] < 3e-4


def test_paper_formulation_passes_v0_and_fails_moving_domain():
    # Same undamped, symmetric rope: at v = 0 both formulations converge identically; at
    # v = 16 m/s the paper's extra kinetic terms (rho v A2^T, rho (v A7 + v^2 A14), the delta_j
    # terms) make the error stall at about 2 % while the consistent one keeps falling.
    still = _time_study(P_PLAIN, "paper", 0.0)
    assert np.all(_orders(still) > 1.9), still
    moving = _time_study(P_PLAIN, "paper", 16.0)
    assert np.all(np.abs(_orders(moving)) < 0.05), moving  # no convergence
    assert moving[-1] > 1e-2
    assert moving[-1] > 300 * _time_study(P_PLAIN, "consistent", 16.0)[-1]


def test_paper_damping_fails_even_at_rest(paper_params):
    # zeta Qa A2^T is a dashpot zeta Qa / 2 at the lower end, not Kelvin-Voigt damping: with the
    # paper's zeta the manufactured error is O(1) at v = 0 (docs/model.md, errata).
    errors = _time_study(paper_params, "paper", 0.0)
    assert min(errors) > 0.1, errors


def _energy_run(params, formulation):
    dev = jh.DriveDeviation()  # fixed upper ends
    profile = jh.ConstantLength(length=300.0, duration=2.0)
    cfg = jh.SolverConfig(n_elements=4, dt=1e-3, slack="off", initial="zero", formulation=formulation)
    Q, V, _, system = vf.trajectory(params, profile, dev, cfg, 2000)
    E = np.asarray(jax.vmap(lambda q, v: vf.energy(system, q, v))(Q, V))
    D = np.asarray(jax.vmap(lambda a, b: vf.dissipation(system, a, b, cfg.dt))(V[:-1], V[1:]))
    kinetic = np.asarray(jax.vmap(lambda v: 0.5 * v @ (system.M @ v))(V))
    return E, D, kinetic


@pytest.mark.parametrize("formulation", ["paper", "consistent"])
def test_energy_is_conserved_without_damping(formulation):
    # Released from Q = 0 (not the static state): the ropes and conveyance oscillate with ~80 J
    # of kinetic energy; average-acceleration Newmark conserves the discrete energy exactly.
    E, D, kinetic = _energy_run(jh.HoistParams.paper(zeta_u=0.0, zeta_th=0.0, c_c=0.0, Qc=QB), formulation)
    assert kinetic.max() > 10.0
    assert np.all(D == 0.0)
    assert np.abs(E - E[0]).max() < 1e-12 * kinetic.max() * 100


@pytest.mark.parametrize("formulation", ["paper", "consistent"])
def test_energy_decay_equals_dissipation(formulation):
    E, D, kinetic = _energy_run(jh.HoistParams.paper(Qc=QB), formulation)
    assert D.sum() > 1.0 and np.all(D >= -1e-15)  # it does dissipate, never creates energy
    balance = np.cumsum(E[1:] - E[:-1] + D)
    assert np.abs(balance).max() < 1e-10 * D.sum()


def test_kelvin_voigt_damping_is_stiffness_proportional(paper_params):
    # At v = 0 the consistent rope damping is zeta x the elastic stiffness (zeta_u = zeta_th):
    # every rope mode gets the Kelvin-Voigt ratio zeta w / 2. The paper's is not.
    from jaxhoist.assembly import assemble

    for formulation, proportional in (("consistent", True), ("paper", False)):
        s = assemble(paper_params, 500.0, 0.0, 0.0, 5, formulation=formulation)
        C, K = np.asarray(s.C.ropes), np.asarray(s.K.ropes)
        err = np.abs(C - 1.3e-4 * K).max() / np.abs(1.3e-4 * K).max()
        assert (err < 1e-13) == proportional, (formulation, err)
