"""Global mass, damping, stiffness and load of ropes + conveyance (MODEL.md sections 1, 3).

DOF layout (``Layout``): rope i occupies ``[i*2N, (i+1)*2N)`` with its N = 2n+1 longitudinal
nodal displacements u_{i,0..2n} [m] first and its torsional angles theta_{i,0..2n} [rad]
second; the last three DOFs are the conveyance's u_c [m], theta_c [rad], phi_c [rad].
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .elements import rope_element_matrices


class Layout(NamedTuple):
    """Static DOF bookkeeping for ``k`` ropes of ``n`` elements."""

    k: int
    n: int

    @property
    def nodes(self) -> int:
        return 2 * self.n + 1

    @property
    def per_rope(self) -> int:
        return 2 * self.nodes

    @property
    def size(self) -> int:
        return self.k * self.per_rope + 3

    def u(self, rope, node):
        """Index of u_{rope,node} (rope and node may be arrays)."""
        return rope * self.per_rope + node

    def theta(self, rope, node):
        return rope * self.per_rope + self.nodes + node

    @property
    def conveyance(self) -> int:
        """Index of u_c; theta_c and phi_c follow."""
        return self.k * self.per_rope


def _element_dofs(n: int) -> np.ndarray:
    """Per-rope DOF indices touched by each element, shape ``(n, 6)`` (u nodes then theta)."""
    nodes = 2 * np.arange(n)[:, None] + np.arange(3)[None, :]
    return np.concatenate([nodes, nodes + 2 * n + 1], axis=1)


class System(NamedTuple):
    """Dense global matrices at one instant: M, C, K ``(D, D)`` and load F ``(D,)``."""

    M: jnp.ndarray
    C: jnp.ndarray
    K: jnp.ndarray
    F: jnp.ndarray


def _rope_blocks(params, length, velocity, acceleration, n):
    """Per-rope assembled matrices ``(k, 2N, 2N)`` and loads ``(k, 2N)`` (FEM scatter)."""
    el = rope_element_matrices(params, length, velocity, acceleration, n)
    dofs = _element_dofs(n)
    size = 2 * (2 * n + 1)
    k = params.n_ropes
    rows, cols = dofs[:, :, None], dofs[:, None, :]

    def assemble(mat):
        return jnp.zeros((k, size, size)).at[:, rows, cols].add(mat)

    f = jnp.zeros((k, size)).at[:, dofs].add(el.f)
    return assemble(el.m), assemble(el.c), assemble(el.k), f


def _block_diag(ropes, conv):
    """Place ``(k, s, s)`` rope blocks and a ``(3, 3)`` conveyance block on a diagonal."""
    k, s, _ = ropes.shape
    eye = jnp.eye(k)
    top = jnp.einsum("ij,iab->iajb", eye, ropes).reshape(k * s, k * s)
    out = jnp.zeros((k * s + 3, k * s + 3))
    return out.at[: k * s, : k * s].set(top).at[k * s:, k * s:].set(conv)


def conveyance_blocks(params, acceleration):
    """M_c, C_c, K_c (3x3) and F_c (3,) on (u_c, theta_c, phi_c) (eq. 15)."""
    p = params
    Mc = jnp.diag(jnp.stack([p.m_c, p.J_cx, p.J_cz]))
    zero = jnp.zeros_like(p.m_c)
    Cc = jnp.diag(jnp.stack([zero, 8 * p.c_c * p.r1**2, 4 * p.c_c * p.r2**2]))
    Kc = jnp.diag(jnp.stack([zero, 8 * p.k_c * p.r1**2, 4 * p.k_c * p.r2**2]))
    Fc = jnp.stack([p.m_c * (p.g - acceleration), zero, zero])
    return Mc, Cc, Kc, Fc


def assemble(params, length, velocity, acceleration, n: int) -> System:
    """Global M, C, K, F of the unconstrained system at l, v, a (SI units)."""
    m, c, k, f = _rope_blocks(params, length, velocity, acceleration, n)
    Mc, Cc, Kc, Fc = conveyance_blocks(params, acceleration)
    return System(_block_diag(m, Mc), _block_diag(c, Cc), _block_diag(k, Kc),
                  jnp.concatenate([f.reshape(-1), Fc]))
