"""Global mass, damping, stiffness and load of ropes + conveyance (docs/model.md).

DOF layout (``Layout``): rope i occupies ``[i*2N, (i+1)*2N)`` with its N = 2n+1 longitudinal
nodal displacements u_{i,0..2n} [m] first and its torsional angles theta_{i,0..2n} [rad]
second; then the conveyance's u_c [m], theta_c [rad], phi_c [rad]; with a tension equaliser
(``params.equaliser``) the k piston displacements y_1..y_k [m] come last (docs/equaliser.md).
The conveyance DOFs and the pistons are the "small" DOFs of the structured solve.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .elements import Integrals, all_integrals, element_matrices, rope_element_matrices
from .equaliser import small_blocks as equaliser_blocks
from .params import ROPE_FIELDS


class Layout(NamedTuple):
    """Static DOF bookkeeping for ``k`` ropes of ``n`` elements and ``pistons`` equaliser
    cylinders (0 without an equaliser, else k)."""

    k: int
    n: int
    pistons: int = 0

    @property
    def nodes(self) -> int:
        return 2 * self.n + 1

    @property
    def per_rope(self) -> int:
        return 2 * self.nodes

    @property
    def size(self) -> int:
        return self.k * self.per_rope + 3 + self.pistons

    @property
    def small(self) -> int:
        """Number of small DOFs: the conveyance's 3 and the pistons."""
        return 3 + self.pistons

    def piston(self, cylinder):
        """Index of y_cylinder (may be an array); only with ``pistons`` > 0."""
        return self.conveyance + 3 + cylinder

    def u(self, rope, node):
        """Index of u_{rope,node} (rope and node may be arrays)."""
        return rope * self.per_rope + node

    def theta(self, rope, node):
        return rope * self.per_rope + self.nodes + node

    @property
    def conveyance(self) -> int:
        """Index of u_c; theta_c and phi_c follow."""
        return self.k * self.per_rope


def element_dofs(n: int) -> np.ndarray:
    """Per-rope DOF indices touched by each element, shape ``(n, 6)`` (u nodes then theta)."""
    nodes = 2 * np.arange(n)[:, None] + np.arange(3)[None, :]
    return np.concatenate([nodes, nodes + 2 * n + 1], axis=1)


class Blocks(NamedTuple):
    """A block-diagonal global matrix: rope blocks as element matrices and the small DOFs.

    ``ropes`` ``(k, n, 6, 6)``: rope i's matrix is the sum of its element matrices (rows and
    columns in the element's local order u_a, u_b, u_c, theta_a, theta_b, theta_c of its nodes
    2j, 2j+1, 2j+2); ``conv`` ``(m, m)`` on the small DOFs (m = 3, the conveyance, or 3 + k
    with an equaliser's pistons). Ropes are coupled to each other and to the conveyance
    only through the constraints, and each rope's matrix is banded, so nothing in the time loop
    forms a dense matrix: products and solves work on the element matrices at O(n) cost.
    """

    ropes: jnp.ndarray
    conv: jnp.ndarray

    def rope_dense(self) -> jnp.ndarray:
        """The assembled rope matrices ``(k, 2N, 2N)`` (FEM scatter; tests and eigenproblems)."""
        k, n = self.ropes.shape[:2]
        dofs = element_dofs(n)
        size = 2 * (2 * n + 1)
        return jnp.zeros((k, size, size), self.ropes.dtype).at[:, dofs[:, :, None], dofs[:, None, :]].add(self.ropes)

    def dense(self) -> jnp.ndarray:
        """The ``(D, D)`` dense matrix."""
        return _block_diag(self.rope_dense(), self.conv)

    def __matmul__(self, x):
        k, n = self.ropes.shape[:2]
        s = 2 * (2 * n + 1)
        xr = x[: k * s].reshape(k, s)[:, element_dofs(n)]  # (k, n, 6): static gather
        y = jnp.einsum("knab,knb->kna", self.ropes, xr)
        return jnp.concatenate([sum_to_nodes(y).reshape(-1), self.conv @ x[k * s :]])


def load_matrix(C: Blocks, K: Blocks) -> jnp.ndarray:
    """The dense rope blocks of [C | K] side by side, ``(k, 2N, 4N)``: the load F - C V - K Q
    of all ropes is then one small matrix product (one GEMM across designs under ``vmap``
    when the designs share C and K) instead of element gathers, products and scatters."""
    return jnp.concatenate([C.rope_dense(), K.rope_dense()], axis=-1)


def stacked_load_matrix(C: Blocks, K: Blocks) -> jnp.ndarray:
    """The element blocks of [C | K] side by side, ``(..., k, n, 6, 12)``, for `stacked_load`."""
    return jnp.concatenate([C.ropes, K.ropes], axis=-1)


@functools.lru_cache(maxsize=16)
def assembly_matrix(n: int) -> np.ndarray:
    """The 0/1 matrix ``(6n, 2N)`` that sums element vectors (element-major, local order) into
    rope vectors (u then theta): ``sum_to_nodes(el) == el.reshape(..., 6n) @ assembly_matrix(n)``."""
    per_element = np.zeros((n, 6, 2 * (2 * n + 1)))
    for j, dofs in enumerate(element_dofs(n)):
        per_element[j, np.arange(6), dofs] = 1.0
    A = per_element.reshape(6 * n, -1)
    A.setflags(write=False)
    return A


def stacked_load(ck, V, Q):
    """The ropes' C V + K Q ``(k, 2N)`` [N on u rows, N m on theta rows] from
    `stacked_load_matrix` ``ck`` ``(k, n, 6, 12)`` and the ropes' velocities and displacements
    ``V``, ``Q`` ``(k, 2N)`` [m/s, rad/s; m, rad] (u then theta, as in `Layout`).

    Three kernels (one gather of [V | Q], one batched product per element, one product with
    the constant `assembly_matrix`) instead of the ~14 of ``C @ V + K @ Q`` (two gathers, two
    products and the static slices, pads and concatenations of `sum_to_nodes`). The
    assembly matrix has O(n^2) entries: meant for short ropes.
    """
    k, n = ck.shape[:2]
    dofs = element_dofs(n)
    x = jnp.concatenate([V, Q], axis=-1)[:, np.concatenate([dofs, dofs + V.shape[-1]], axis=-1)]  # (k, n, 12)
    y = jnp.einsum("knab,knb->kna", ck, x).reshape(k, 6 * n)
    return y @ assembly_matrix(n)


def sum_to_nodes(el):
    """Assemble element vectors ``(..., n, 6)`` into rope vectors ``(..., 2N)`` (u then theta)."""
    return jnp.concatenate([node_sum(el[..., :3]), node_sum(el[..., 3:])], -1)


def node_sum(e):
    """Assemble per-element node values ``(..., n, 3)`` into ``(..., 2n + 1)`` nodal sums.

    Written with static slices instead of a scatter-add: element j's first node 2j also
    receives element j-1's last node.
    """
    zero = jnp.zeros_like(e[..., :1, 0])
    corners = jnp.concatenate([e[..., 0], zero], -1) + jnp.concatenate([zero, e[..., 2]], -1)
    pairs = jnp.stack([corners[..., :-1], e[..., 1]], -1).reshape(*e.shape[:-2], -1)
    return jnp.concatenate([pairs, corners[..., -1:]], -1)


def combine(*terms):
    """Linear combination sum_i c_i B_i of ``(c_i, Blocks)`` pairs."""
    return Blocks(sum(c * b.ropes for c, b in terms), sum(c * b.conv for c, b in terms))


class System(NamedTuple):
    """Global matrices at one instant: M, C, K as ``Blocks`` and the load F ``(D,)``."""

    M: Blocks
    C: Blocks
    K: Blocks
    F: jnp.ndarray


def _rope_blocks(params, length, velocity, acceleration, n, formulation):
    """Element matrices ``(k, n, 6, 6)`` and assembled loads ``(k, 2N)`` by direct quadrature."""
    el = rope_element_matrices(params, length, velocity, acceleration, n, formulation)
    return el.mass, el.damping, el.stiffness, sum_to_nodes(el.load)


def _block_diag(ropes, conv):
    """Place ``(k, s, s)`` rope blocks and an ``(m, m)`` small block on a diagonal."""
    k, s, _ = ropes.shape
    m = conv.shape[-1]
    eye = jnp.eye(k)
    top = jnp.einsum("ij,iab->iajb", eye, ropes).reshape(k * s, k * s)
    out = jnp.zeros((k * s + m, k * s + m))
    return out.at[: k * s, : k * s].set(top).at[k * s :, k * s :].set(conv)


def conveyance_blocks(params, acceleration):
    """M_c, C_c, K_c (3x3) and F_c (3,) on (u_c, theta_c, phi_c) (eq. 15)."""
    p = params
    Mc = jnp.diag(jnp.stack([p.m_c, p.J_cx, p.J_cz]))
    zero = jnp.zeros_like(p.m_c)
    Cc = jnp.diag(jnp.stack([zero, 8 * p.c_c * p.r1**2, 4 * p.c_c * p.r2**2]))
    Kc = jnp.diag(jnp.stack([zero, 8 * p.k_c * p.r1**2, 4 * p.k_c * p.r2**2]))
    Fc = jnp.stack([p.m_c * (p.g - acceleration), zero, zero])
    return Mc, Cc, Kc, Fc


def assemble_reference(params, length, velocity, acceleration, n: int, formulation: str = "paper") -> System:
    """Global M, C, K, F at l, v, a by quadrature of every element and FEM scatter.

    The direct route (used by tests as the reference for `assemble`).
    """
    m, c, k, f = _rope_blocks(params, length, velocity, acceleration, n, formulation)
    return _with_conveyance(params, acceleration, m, c, k, f)


def small_blocks(params, acceleration):
    """M, C, K ``(m, m)`` and F ``(m,)`` of the small DOFs: `conveyance_blocks`, and with an
    equaliser the pistons' diagonal blocks (`jaxhoist.equaliser.small_blocks`)."""
    blocks = conveyance_blocks(params, acceleration)
    if params.equaliser is None:
        return blocks
    pistons = equaliser_blocks(params.equaliser)
    diag = [
        jnp.block([[a, jnp.zeros((3, b.shape[0]))], [jnp.zeros((b.shape[0], 3)), b]])
        for a, b in zip(blocks[:3], pistons[:3])
    ]
    return (*diag, jnp.concatenate([blocks[3], pistons[3]]))


def _with_conveyance(params, acceleration, m, c, k, f):
    Mc, Cc, Kc, Fc = small_blocks(params, acceleration)
    return System(Blocks(m, Mc), Blocks(c, Cc), Blocks(k, Kc), jnp.concatenate([f.reshape(-1), Fc]))


# Each integral is a fixed matrix times monomials of (l, v, a) (docs/model.md): N depends
# on t only through x / l, so dx brings l, N_x 1/l, N_t v/l, N_tt v^2/l^2 and a/l.
_MONOMIALS = {
    "A1": ("l",),
    "A2": ("1",),
    "A3": ("v",),
    "A4": ("1/l",),
    "A5": ("v/l",),
    "A6": ("v2/l", "a"),
    "A7": ("v/l",),
    "A8": ("l",),
    "A9": ("1",),
    "A10": ("1",),
    "A11": ("1",),
    "A12": ("v/l",),
    "A13": ("1/l",),
    "A14": ("1/l",),
    "A15": ("l",),
    "A16": ("v/l2",),
    "A17": ("1/l2",),
}
# A sample (l, v, a) at which exactly that monomial of each integral is 1 and the others 0.
_PROBES = {
    "l": (1.0, 0.0, 0.0),
    "1": (1.0, 0.0, 0.0),
    "1/l": (1.0, 0.0, 0.0),
    "v": (1.0, 1.0, 0.0),
    "v/l": (1.0, 1.0, 0.0),
    "v2/l": (1.0, 1.0, 0.0),
    "a": (1.0, 0.0, 1.0),
    "v/l2": (1.0, 1.0, 0.0),
    "1/l2": (1.0, 0.0, 0.0),
}


def _monomial(name, l, v, a):
    return {
        "l": l,
        "1": 1.0,
        "1/l": 1.0 / l,
        "v": v,
        "v/l": v / l,
        "v2/l": v * v / l,
        "a": a,
        "v/l2": v / (l * l),
        "1/l2": 1.0 / (l * l),
    }[name]


def integral_basis(n: int) -> dict:
    """Per-element integrals for each (name, monomial): ``{(name, mono): (n, 3, 3) or (n, 3)}``.

    Computed once per n (cached) by the same Gauss quadrature as
    `jaxhoist.elements.all_integrals`, as concrete NumPy arrays: constants of any program
    that uses them (traced inside ``jit`` they cost ~3.7k equations and XLA's constant folding
    in every compilation). The point values A10-A13 are kept for the last element only
    (delta_j of the Appendix).
    """
    return dict(_integral_basis(n))


@functools.lru_cache(maxsize=16)
def _integral_basis(n: int) -> dict:
    last = (np.arange(n) == n - 1).astype(np.float64)
    out = {}
    for mono, (l, v, a) in _PROBES.items():
        # NumPy quadrature: concrete even inside a trace, and ~1000x faster than eager
        # jax.numpy (measured 5.4 s per n, one dispatched op at a time).
        A = all_integrals(l, v, a, n, xp=np)
        for name, monos in _MONOMIALS.items():
            if mono in monos:
                vals = np.array(getattr(A, name), dtype=np.float64)
                if name in ("A10", "A11", "A12", "A13"):
                    vals = vals * last.reshape((-1,) + (1,) * (vals.ndim - 1))
                vals.setflags(write=False)
                out[(name, mono)] = vals
    return out


def assemble(
    params, length, velocity, acceleration, n: int, basis: dict | None = None, formulation: str = "paper"
) -> System:
    """Global M, C, K, F of the unconstrained system at l, v, a (SI units) in ``formulation``.

    The element integrals are formed by exact scaling of the precomputed ``basis`` (see
    `integral_basis`), so this equals element-by-element quadrature (tested against
    `assemble_reference`) at a cost independent of quadrature and linear in n. The
    rope matrices stay in element form (`Blocks`); the loads are assembled.
    """
    basis = integral_basis(n) if basis is None else basis
    l, v, a = length, velocity, acceleration
    # Integrals a formulation does not use are dead code that XLA removes.
    ints: dict[str, Any] = {
        name: sum(_monomial(m, l, v, a) * basis[(name, m)] for m in monos) for name, monos in _MONOMIALS.items()
    }
    A = Integrals(**ints)
    ropes = {name: getattr(params, name) for name in ROPE_FIELDS}

    def one(rope):  # A10-A13 are already zero except in the last element: delta_j = 1 here
        return jax.vmap(
            lambda Aj: element_matrices(Aj, 1.0, rope, l, v, a, params.m_c, params.g, params.n_ropes, formulation)
        )(A)

    el = jax.vmap(one)(ropes)
    return _with_conveyance(params, a, el.mass, el.damping, el.stiffness, sum_to_nodes(el.load))
