"""A plain NumPy implementation of the same model, as a researcher porting the paper would write it.

Per step: Gauss quadrature of the element integrals (vectorised over elements), element
matrices, ``np.add.at`` assembly into dense global matrices, one dense KKT system with
``numpy.linalg.solve`` (constraints with multipliers), average-acceleration Newmark with
restarts at the jumps of a(t). Tight ropes (no slack switching). Written from MODEL.md,
independently of the jaxhoist package: it is also the cross-check of
``tests/test_peers.py``.
"""

from __future__ import annotations

import numpy as np

TABLE1 = dict(
    rho=11.5,
    J=4.518e-3,
    Qa=1.746e8,
    Qb=8.539e5,
    Qc=7.969e5,
    Qd=1.227e4,
    zu=1.3e-4,
    zt=1.3e-4,
    m_c=20e3,
    J_cx=8.313e3,
    J_cz=1.155e4,
    k_c=8e5,
    c_c=6.7e4,
    r1=1.1,
    r2=0.8,
    d=0.35,
    R=2.5,
    g=9.81,
)
_GX, _GW = np.polynomial.legendre.leggauss(3)
_GS, _GW = 0.5 * (_GX + 1), 0.5 * _GW


def profile(t, l0=30.0, l_max=1566.0, v_max=16.0, a_max=1.0, side=0.0):
    t1 = v_max / a_max
    t2 = t1 + (l_max - l0 - v_max * t1) / v_max
    t3 = t2 + t1
    ta = t + side * 1e-9
    a = a_max if 0 <= ta < t1 else (-a_max if t2 <= ta < t3 else 0.0)
    tc = min(max(t, 0.0), t3)
    if tc < t1:
        return l0 + 0.5 * a_max * tc**2, a_max * tc, a
    if tc < t2:
        return l0 + 0.5 * a_max * t1**2 + v_max * (tc - t1), v_max, a
    td = tc - t2
    return l0 + 0.5 * a_max * t1**2 + v_max * (t2 - t1) + v_max * td - 0.5 * a_max * td**2, v_max - a_max * td, a


def deviation(l, v, a, xi, kappa_s, l0=30.0, R=2.5):
    lobes = np.array([1.0, 2.0])
    xis = np.array([0.0, xi])
    s = l - l0
    p = lobes * s / R
    slope = kappa_s * lobes * np.cos(p) + xis
    return (kappa_s * R * np.sin(p) + xis * s, slope * v, slope * a - kappa_s * lobes**2 * np.sin(p) * v**2 / R)


class Model:
    def __init__(self, n=5, **over):
        self.p = dict(TABLE1, **over)
        self.n, self.k = n, 2
        self.N = 2 * n + 1
        self.P = 2 * self.N
        self.D = self.k * self.P + 3
        nodes = 2 * np.arange(n)[:, None] + np.arange(3)
        self.dofs = np.concatenate([nodes, nodes + self.N], axis=1)  # (n, 6) per rope
        G = np.zeros((4 * self.k, self.D))
        for i in range(self.k):
            o, s_i = i * self.P, (self.k + 1) / 2 - (i + 1)
            G[i, o] = 1.0
            G[self.k + i, o + self.N] = 1.0
            G[2 * self.k + i, o + 2 * n] = 1.0
            G[2 * self.k + i, self.k * self.P] = -1.0
            G[2 * self.k + i, self.k * self.P + 2] = -s_i * self.p["d"]
            G[3 * self.k + i, o + self.N + 2 * n] = 1.0
            G[3 * self.k + i, self.k * self.P + 1] = -1.0
        self.G = G

    def matrices(self, l, v, a):
        p, n = self.p, self.n
        s = _GS[None, :]
        j = np.arange(n)[:, None]
        xi = s + j  # (n, 3 quadrature points)
        Nf = np.stack([(1 - s) * (1 - 2 * s), 4 * s * (1 - s), s * (2 * s - 1)], -1) * np.ones((n, 1, 1))
        dN = np.stack([4 * s - 3, 4 - 8 * s, 4 * s - 1], -1) * np.ones((n, 1, 1))
        ddN = np.array([4.0, -8.0, 4.0])
        Nx, Nxx = n / l * dN, (n / l) ** 2 * ddN * np.ones_like(dN)
        Nt = -(xi * v / l)[..., None] * dN
        Ntx = -(n * v / l**2) * (dN + xi[..., None] * ddN)
        Ntt = (v**2 / l**2) * xi[..., None] ** 2 * ddN + (xi * (2 * v**2 / l**2 - a / l))[..., None] * dN
        x = xi * l / n
        w = _GW * l / n
        I = lambda A, B: np.einsum("q,jqa,jqb->jab", w, A, B)
        A1, A2, A3, A4, A5 = I(Nf, Nf), I(Nx, Nf), I(Nf, Nt), I(Nx, Nx), I(Nx, Nt)
        A6, A7, A14 = I(Nf, Ntt), I(Nf, Ntx), I(Nf, Nxx)
        A8, A9 = np.einsum("q,jqa->ja", w, Nf), np.einsum("q,jqa->ja", w, Nx)
        A15 = np.einsum("q,jq,jqa->ja", w, x, Nx)
        d = np.zeros((n, 1, 1))
        d[-1] = 1.0
        e3 = np.array([0.0, 0.0, 1.0])
        dN1 = np.array([1.0, -4.0, 3.0])
        A10 = e3
        A11 = np.outer(e3, e3)
        A12 = np.outer(e3, -(n * v / l) * dN1)
        A13 = np.outer(e3, (n / l) * dN1)
        A2T = np.swapaxes(A2, 1, 2)
        ck = 2 * A3 + 2 * v * A2T - v * A2 + d * v * A11
        kk = A6 + 2 * v * A7 + a * A2T + v**2 * A14 - v**2 * A4 - v * A5 + d * (v * A12 + v**2 * A13)
        rho, J, Qa, Qb, Qc, Qd = (p[x] for x in ("rho", "J", "Qa", "Qb", "Qc", "Qd"))
        mk = p["m_c"] / self.k
        g = p["g"]
        M = np.zeros((self.D, self.D))
        C = np.zeros_like(M)
        K = np.zeros_like(M)
        F = np.zeros(self.D)
        blk = lambda a11, a12, a21, a22: np.concatenate(
            [np.concatenate([a11, a12], 2), np.concatenate([a21, a22], 2)], 1
        )
        z = np.zeros_like(A1)
        me = blk(rho * A1, z, z, J * A1)
        ce = blk(rho * ck + p["zu"] * Qa * A2T, p["zu"] * Qb * A2T, p["zt"] * Qc * A2T, J * ck + p["zt"] * Qd * A2T)
        ks = 0.5 * (Qb + Qc) * A4
        ke = blk(
            rho * kk + Qa * A4 + p["zu"] * Qa * A7,
            ks + p["zu"] * Qb * A7,
            ks + p["zt"] * Qc * A7,
            J * kk + Qd * A4 + p["zt"] * Qd * A7,
        )
        fu = (
            rho * v**2 * A9
            + rho * (g - a) * A8
            - (rho * g * l + mk * g) * A9
            + rho * g * A15
            - d[:, :, 0] * rho * v**2 * A10
        )
        ft = (-(mk + rho * l) * g * A9 + rho * g * A15) * Qc / Qa
        fe = np.concatenate([fu, ft], 1)
        for i in range(self.k):
            dofs = self.dofs + i * self.P
            r, c = dofs[:, :, None], dofs[:, None, :]
            np.add.at(M, (r, c), me)
            np.add.at(C, (r, c), ce)
            np.add.at(K, (r, c), ke)
            np.add.at(F, dofs, fe)
        o = self.k * self.P
        M[o:, o:] = np.diag([p["m_c"], p["J_cx"], p["J_cz"]])
        C[o:, o:] = np.diag([0.0, 8 * p["c_c"] * p["r1"] ** 2, 4 * p["c_c"] * p["r2"] ** 2])
        K[o:, o:] = np.diag([0.0, 8 * p["k_c"] * p["r1"] ** 2, 4 * p["k_c"] * p["r2"] ** 2])
        F[o] = p["m_c"] * (g - a)
        return M, C, K, F

    def kkt(self, A, rhs, r):
        m = self.G.shape[0]
        S = np.block([[A, -self.G.T], [self.G, np.zeros((m, m))]])
        sol = np.linalg.solve(S, np.concatenate([rhs, r]))
        return sol[: self.D], sol[self.D :]

    def tension_bottom(self, Q, l):
        n, N = self.n, self.N
        dN1 = np.array([1.0, -4.0, 3.0]) * n / l
        out = []
        for i in range(self.k):
            o = i * self.P
            eps, phi = Q[o + 2 * n - 2 : o + 2 * n + 1] @ dN1, Q[o + N + 2 * n - 2 : o + N + 2 * n + 1] @ dN1
            out.append(self.p["m_c"] * self.p["g"] / self.k + self.p["Qa"] * eps + self.p["Qb"] * phi)
        return np.array(out)

    def run(self, xi=5e-4, kappa_s=1e-3, dt=1e-3, t_end=5.0, record_every=10, beta=0.25, gamma=0.5):
        steps = int(round(t_end / dt))
        rb = lambda e: np.concatenate([e, np.zeros(3 * self.k)])
        l, v, a = profile(0.0)
        M0, C0, K0, F0 = self.matrices(l, 0.0, 0.0)
        e, de, dde = deviation(l, 0.0, 0.0, xi, kappa_s)
        Q, _ = self.kkt(K0, F0, rb(e))
        V = np.zeros(self.D)
        l, v, a = profile(0.0, side=1)
        M, C, K, F = self.matrices(l, v, a)
        e, de, dde = deviation(l, v, a, xi, kappa_s)
        A, lam = self.kkt(M, F - C @ V - K @ Q, rb(dde))
        rec_t, rec_T, rec_top = [0.0], [self.tension_bottom(Q, l)], [-lam[: self.k]]
        for i in range(1, steps + 1):
            t = i * dt
            l, v, a = profile(t, side=-1)
            M, C, K, F = self.matrices(l, v, a)
            e, de, dde = deviation(l, v, a, xi, kappa_s)
            Qp = Q + dt * V + dt**2 * (0.5 - beta) * A
            Vp = V + dt * (1 - gamma) * A
            A, lam = self.kkt(
                M + gamma * dt * C + beta * dt**2 * K, F - C @ Vp - K @ Qp, (rb(e) - self.G @ Qp) / (beta * dt**2)
            )
            Q, V = Qp + beta * dt**2 * A, Vp + gamma * dt * A
            if profile(t, side=-1)[2] != profile(t, side=1)[2]:  # restart at a jump of a(t)
                l, v, a = profile(t, side=1)
                M, C, K, F = self.matrices(l, v, a)
                e, de, dde = deviation(l, v, a, xi, kappa_s)
                A, lam = self.kkt(M, F - C @ V - K @ Q, rb(dde) - (self.G @ Q - rb(e)) / (beta * dt**2))
            if i % record_every == 0:
                rec_t.append(t)
                rec_T.append(self.tension_bottom(Q, l))
                rec_top.append(-lam[: self.k])
        return np.array(rec_t), np.array(rec_T), np.array(rec_top)
