"""The same tight-rope model as a first-order ODE for ``scipy.integrate.solve_ivp`` (Radau).

Constraints are eliminated by a null-space basis Z of G: Q = G^+ b(t) + Z q, and the
equations are projected with Z^T (the paper's eqs. 17-19). Matrices come from the NumPy peer.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from .numpy_peer import Model, deviation, profile


def run_radau(xi=5e-4, kappa_s=1e-3, n=5, t_end=5.0, record_dt=0.01, rtol=1e-6, atol=1e-8):
    """Bottom tensions ``(steps, k)`` [N] at t = 0, record_dt, ..., t_end, and the RHS count."""
    m = Model(n)
    G = m.G
    Gp = G.T @ np.linalg.inv(G @ G.T)
    _, _, vh = np.linalg.svd(G)
    Z = vh[G.shape[0] :].T
    nq = Z.shape[1]
    rb = lambda e: np.concatenate([e, np.zeros(3 * m.k)])

    def parts(t):
        l, v, a = profile(t)
        M, C, K, F = m.matrices(l, v, a)
        e, de, dde = deviation(l, v, a, xi, kappa_s)
        return l, M, C, K, F, Gp @ rb(e), Gp @ rb(de), Gp @ rb(dde)

    def rhs(t, y):
        q, qd = y[:nq], y[nq:]
        _, M, C, K, F, Qb, Vb, Ab = parts(t)
        f = Z.T @ (F - M @ Ab - C @ (Vb + Z @ qd) - K @ (Qb + Z @ q))
        return np.concatenate([qd, np.linalg.solve(Z.T @ M @ Z, f)])

    def jac(t, y):
        _, M, C, K, *_ = parts(t)
        Mr = Z.T @ M @ Z
        return np.block(
            [[np.zeros((nq, nq)), np.eye(nq)], [-np.linalg.solve(Mr, Z.T @ K @ Z), -np.linalg.solve(Mr, Z.T @ C @ Z)]]
        )

    # Static equilibrium at t = 0, as in the other implementations.
    l0 = profile(0.0)[0]
    _, _, K0, F0 = m.matrices(l0, 0.0, 0.0)
    Q0, _ = m.kkt(K0, F0, rb(deviation(l0, 0.0, 0.0, xi, kappa_s)[0]))
    y0 = np.concatenate([Z.T @ (Q0 - parts(0.0)[5]), np.zeros(nq)])
    t_eval = np.arange(int(round(t_end / record_dt)) + 1) * record_dt
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="Radau", t_eval=t_eval, rtol=rtol, atol=atol, jac=jac)
    T = np.array([m.tension_bottom(parts(t)[5] + Z @ sol.y[:nq, i], profile(t)[0]) for i, t in enumerate(sol.t)])
    return sol.t, T, sol.nfev
