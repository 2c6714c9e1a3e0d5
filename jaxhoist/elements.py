"""Variable-domain three-node elements: integrals A1-A15 and element matrices (Appendix A1).

Everything on this page follows MODEL.md sections 2-3. An element's nodes sit at fixed
fractions of l(t), so its shape functions depend on time at fixed x (N_t, N_tx, N_tt).
Every integrand is a polynomial of degree <= 4 in the local coordinate s, so the 3-point
Gauss-Legendre rule used here is exact.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


def gauss_legendre(order: int):
    """Points and weights of the ``order``-point Gauss-Legendre rule on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(order)
    return jnp.asarray(0.5 * (x + 1.0)), jnp.asarray(0.5 * w)


def shape(s):
    """Quadratic Lagrange shape functions N(s) and dN/ds, d2N/ds2, each of shape ``(3,)``."""
    n = jnp.stack([(1 - s) * (1 - 2 * s), 4 * s * (1 - s), s * (2 * s - 1)])
    dn = jnp.stack([4 * s - 3, 4 - 8 * s, 4 * s - 1])
    ddn = jnp.array([4.0, -8.0, 4.0]) + 0.0 * s
    return n, dn, ddn


class Integrals(NamedTuple):
    """Element integrals (A3) of one element; 3x3 matrices unless noted, SI units of l, v, a.

    A8, A9, A10, A15 are ``(3,)`` vectors. A10-A13 are the point values at x = l of the
    element's shape functions (s = 1); they enter only the last element (delta_j).
    """

    A1: jnp.ndarray
    A2: jnp.ndarray
    A3: jnp.ndarray
    A4: jnp.ndarray
    A5: jnp.ndarray
    A6: jnp.ndarray
    A7: jnp.ndarray
    A8: jnp.ndarray
    A9: jnp.ndarray
    A10: jnp.ndarray
    A11: jnp.ndarray
    A12: jnp.ndarray
    A13: jnp.ndarray
    A14: jnp.ndarray
    A15: jnp.ndarray


def _fields(s, j, length, velocity, acceleration, n):
    """N, N_x, N_xx, N_t, N_tx, N_tt and x at local coordinate s of element j (0-based)."""
    l, v, a = length, velocity, acceleration
    xi = s + j  # n x / l
    N, dN, ddN = shape(s)
    Nx = (n / l) * dN
    Nxx = (n / l) ** 2 * ddN
    Nt = -(xi * v / l) * dN
    Ntx = -(n * v / l**2) * (dN + xi * ddN)
    Ntt = (v**2 / l**2) * xi**2 * ddN + xi * (2 * v**2 / l**2 - a / l) * dN
    x = xi * l / n
    return N, Nx, Nxx, Nt, Ntx, Ntt, x


def _integrands(s, j, length, velocity, acceleration, n):
    N, Nx, Nxx, Nt, Ntx, Ntt, x = _fields(s, j, length, velocity, acceleration, n)
    o = jnp.outer
    return (o(N, N), o(Nx, N), o(N, Nt), o(Nx, Nx), o(Nx, Nt), o(N, Ntt), o(N, Ntx),
            N, Nx, o(N, Nxx), x * Nx)


def element_integrals(j, length, velocity, acceleration, n: int, order: int = 3) -> Integrals:
    """A1-A15 of element ``j`` (0-based, may be an array under ``vmap``) of ``n`` elements.

    ``order``-point Gauss-Legendre quadrature (3 is exact). dx = (l/n) ds.
    """
    pts, wts = gauss_legendre(order)
    vals = jax.vmap(lambda s: _integrands(s, j, length, velocity, acceleration, n))(pts)
    jac = length / n
    A1, A2, A3, A4, A5, A6, A7, A8, A9, A14, A15 = (jnp.tensordot(wts, v, axes=1) * jac for v in vals)
    # Point values at the lower end x = l (s = 1 of the last element; delta_j selects it).
    N, Nx, _, Nt, _, _, _ = _fields(jnp.float64(1.0), j, length, velocity, acceleration, n)
    return Integrals(A1, A2, A3, A4, A5, A6, A7, A8, A9, N, jnp.outer(N, N), jnp.outer(N, Nt),
                     jnp.outer(N, Nx), A14, A15)


def all_integrals(length, velocity, acceleration, n: int, order: int = 3) -> Integrals:
    """A1-A15 of all ``n`` elements, each field with a leading element axis ``(n, ...)``."""
    js = jnp.arange(n, dtype=jnp.float64)
    return jax.vmap(lambda j: element_integrals(j, length, velocity, acceleration, n, order))(js)


class ElementMatrices(NamedTuple):
    """Per-element 6x6 matrices on (u_1..3, theta_1..3) and the 6-vector load."""

    m: jnp.ndarray
    c: jnp.ndarray
    k: jnp.ndarray
    f: jnp.ndarray


def _block(uu, uth, thu, thth):
    return jnp.block([[uu, uth], [thu, thth]])


def element_matrices(A: Integrals, delta, rope, length, velocity, acceleration, m_c, g, k_ropes) -> ElementMatrices:
    """Element matrices of one rope and one element, exactly as MODEL.md section 3.

    Linear in the integrals ``A``: given integrals already assembled over a rope's nodes
    (``(N, N)``, with the point values at x = l placed at the last node and ``delta = 1``) it
    returns the assembled rope matrices directly (``jaxhoist.assembly.assemble``).

    ``rope`` is a dict of this rope's scalars (rho, J, Qa, Qb, Qc, Qd, zeta_u, zeta_th);
    ``delta`` is 1.0 for the last element and 0.0 otherwise (the paper's kappa).
    """
    l, v, a = length, velocity, acceleration
    rho, J, Qa, Qb, Qc, Qd = (rope[k] for k in ("rho", "J", "Qa", "Qb", "Qc", "Qd"))
    zu, zt = rope["zeta_u"], rope["zeta_th"]
    A2T = A.A2.T
    # Kinetic parts shared by the longitudinal (rho) and torsional (J) blocks.
    c_kin = 2 * A.A3 + 2 * v * A2T - v * A.A2 + delta * v * A.A11
    k_kin = (A.A6 + 2 * v * A.A7 + a * A2T + v**2 * A.A14 - v**2 * A.A4 - v * A.A5
             + delta * (v * A.A12 + v**2 * A.A13))

    m_u = rho * A.A1
    c_u = rho * c_kin + zu * Qa * A2T
    k_u = rho * k_kin + Qa * A.A4 + zu * Qa * A.A7
    f_u = (rho * v**2 * A.A9 + rho * (g - a) * A.A8 - (rho * g * l + m_c * g / k_ropes) * A.A9
           + rho * g * A.A15 - delta * rho * v**2 * A.A10)

    m_th = J * A.A1
    c_th = J * c_kin + zt * Qd * A2T
    k_th = J * k_kin + Qd * A.A4 + zt * Qd * A.A7  # [erratum] A14, not the printed A20
    f_th = (-(m_c / k_ropes + rho * l) * g * A.A9 + rho * g * A.A15) * Qc / Qa

    k_sym = 0.5 * (Qb + Qc) * A.A4
    c = _block(c_u, zu * Qb * A2T, zt * Qc * A2T, c_th)
    k = _block(k_u, k_sym + zu * Qb * A.A7, k_sym + zt * Qc * A.A7, k_th)
    z = jnp.zeros_like(m_u)
    m = _block(m_u, z, z, m_th)
    return ElementMatrices(m, c, k, jnp.concatenate([f_u, f_th]))


def rope_element_matrices(params, length, velocity, acceleration, n: int) -> ElementMatrices:
    """Element matrices of every rope and element: fields of shape ``(k, n, 6, 6)`` / ``(k, n, 6)``.

    The integrals are shared by all ropes; the matrices are vmapped over elements and ropes.
    """
    from .params import ROPE_FIELDS

    A = all_integrals(length, velocity, acceleration, n)
    delta = (jnp.arange(n) == n - 1).astype(jnp.float64)
    ropes = {name: getattr(params, name) for name in ROPE_FIELDS}
    k = params.n_ropes

    def one(rope):
        return jax.vmap(lambda Aj, dj: element_matrices(Aj, dj, rope, length, velocity, acceleration,
                                                        params.m_c, params.g, k))(A, delta)

    return jax.vmap(one)(ropes)
