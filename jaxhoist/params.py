"""Physical parameters of a parallel hoist (Table 1 of the paper; docs/model.md)."""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from ._pytree import Leaf, as_float, broadcast_rope, check, is_concrete, pytree_dataclass, set_field, static_field
from .equaliser import Equaliser
from .equaliser import check_values as check_equaliser

#: Rope fields: one value per rope, stored as ``(k,)`` float64 arrays.
ROPE_FIELDS = ("rho", "J", "Qa", "Qb", "Qc", "Qd", "zeta_u", "zeta_th")
#: Optional fields (None when not given).
OPTIONAL_FIELDS = ("breaking_force",)
#: Scalar fields of the conveyance, guides and drums.
SCALAR_FIELDS = ("m_c", "J_cx", "J_cz", "k_c", "c_c", "r1", "r2", "d", "R", "g")


def _positive(x):
    return x > 0


def _nonnegative(x):
    return x >= 0


# (rule in words, predicate) pairs of `check`.
_POSITIVE = ("> 0", _positive)
_NONNEG = (">= 0", _nonnegative)
_RULES = {
    "rho": _POSITIVE,
    "J": _POSITIVE,
    "Qa": _POSITIVE,
    "Qd": _POSITIVE,
    "Qb": ("finite", lambda x: x == x),
    "Qc": ("finite", lambda x: x == x),
    "zeta_u": _NONNEG,
    "zeta_th": _NONNEG,
    "m_c": _POSITIVE,
    "J_cx": _POSITIVE,
    "J_cz": _POSITIVE,
    "k_c": _NONNEG,
    "c_c": _NONNEG,
    "r1": _NONNEG,
    "r2": _NONNEG,
    "d": _NONNEG,
    "R": _POSITIVE,
    "g": _POSITIVE,
}


@pytree_dataclass
class HoistParams:
    """Ropes, conveyance and guides of a k-rope hoist. SI units throughout.

    Rope fields (each a ``(k,)`` array; a scalar is broadcast to all ropes):
      rho [kg/m] mass per length, J [kg m^2/m] polar inertia per length,
      Qa [N] axial stiffness, Qb, Qc [N m] tension-torsion coupling (Costello),
      Qd [N m^2] torsional stiffness, zeta_u, zeta_th [s] damping coefficients.
    Scalar fields: m_c [kg] conveyance mass, J_cx [kg m^2] inertia about the vertical
      axis (theta_c), J_cz [kg m^2] inertia about the horizontal axis (phi_c), k_c [N/m] and
      c_c [N s/m] guide stiffness and damping, r1, r2 [m] guide lever arms, d [m] distance
      between adjacent ropes, R [m] drum radius, g [m/s^2] gravity.
    Optional: breaking_force [N] the minimum breaking force of each rope (a scalar or ``(k,)``;
      None, the default: not given, and no rule or metric invents one).
    ``n_ropes`` (k) is static. Rope i is attached at s_i d from the conveyance centre,
    s_i = (k + 1)/2 - i (docs/model.md).
    ``equaliser``: None (the default: rigid attachments, the paper's model) or a
      `jaxhoist.Equaliser` (hydraulic tension-equalising cylinders between the rope
      ends and the conveyance, docs/equaliser.md); its per-cylinder fields are broadcast to
      ``(k,)``. Whether it is None is static structure (no extra DOFs without one).
    """

    rho: Leaf
    J: Leaf
    Qa: Leaf
    Qb: Leaf
    Qc: Leaf
    Qd: Leaf
    zeta_u: Leaf
    zeta_th: Leaf
    m_c: Leaf
    J_cx: Leaf
    J_cz: Leaf
    k_c: Leaf
    c_c: Leaf
    r1: Leaf
    r2: Leaf
    d: Leaf
    R: Leaf
    g: Leaf = 9.81
    breaking_force: Leaf | None = None
    n_ropes: int = static_field(default=2)
    equaliser: Equaliser | None = None

    def __post_init__(self):
        k = self.n_ropes
        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            raise ValueError(f"n_ropes = {k!r} is invalid; it must be an integer >= 1")
        for name in ROPE_FIELDS:
            set_field(self, name, broadcast_rope(getattr(self, name), k, name))
        if self.breaking_force is not None:
            set_field(self, "breaking_force", broadcast_rope(self.breaking_force, k, "breaking_force"))
        for name in SCALAR_FIELDS:
            value = as_float(getattr(self, name), name)
            if value.ndim != 0:
                raise ValueError(f"{name} has shape {tuple(value.shape)}; it must be a scalar")
            set_field(self, name, value)
        if self.equaliser is not None:
            if not isinstance(self.equaliser, Equaliser):
                raise TypeError(f"equaliser must be None or a jaxhoist.Equaliser, got {type(self.equaliser).__name__}")
            set_field(self, "equaliser", self.equaliser.for_cylinders(k))
        check_values(self)

    @classmethod
    def paper(cls, n_ropes: int = 2, **overrides) -> HoistParams:
        """Table 1 of the paper (decimal points restored, docs/model.md).

        With ``n_ropes != 2`` every rope gets the paper's rope values and the conveyance is
        unchanged (each rope carries ``m_c / k``). ``overrides`` replace any field.
        """
        values: dict[str, Any] = dict(
            rho=11.5,
            J=4.518e-3,
            Qa=1.746e8,
            Qb=8.539e5,
            Qc=7.969e5,
            Qd=1.227e4,
            zeta_u=1.3e-4,
            zeta_th=1.3e-4,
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
        values.update(overrides)
        return cls(n_ropes=n_ropes, **values)

    @property
    def static_tension(self) -> jnp.ndarray:
        """The conveyance's share per rope, m_c g / k [N]: each rope's static tension at x = l."""
        return self.m_c * self.g / self.n_ropes

    @property
    def offsets(self) -> jnp.ndarray:
        """Dimensionless attachment offsets s_i = (k+1)/2 - i, shape ``(k,)``."""
        k = self.n_ropes
        return (k + 1) / 2.0 - jnp.arange(1, k + 1, dtype=jnp.float64)

    def to_dict(self) -> dict:
        """Plain-Python dictionary (lists for rope fields), e.g. for JSON metadata."""
        out: dict = {name: [float(x) for x in getattr(self, name)] for name in ROPE_FIELDS}
        out.update({name: float(getattr(self, name)) for name in SCALAR_FIELDS})
        if self.breaking_force is not None:
            out["breaking_force"] = [float(x) for x in self.breaking_force]
        out["n_ropes"] = self.n_ropes
        if self.equaliser is not None:
            out["equaliser"] = self.equaliser.to_dict()
        return out


def check_values(params: HoistParams) -> None:
    """Validate the values of every field, of any shape (batched included); skipped when traced.

    Raises:
        ValueError: Naming the field, its value and the allowed range.
    """
    for name, (rule, ok) in _RULES.items():
        check(f"HoistParams.{name}", getattr(params, name), rule, ok)
    if params.breaking_force is not None:
        check("HoistParams.breaking_force", params.breaking_force, "> 0 [N]", _positive)
    # Costello's stiffness must be positive definite, or the rope has no stable rest state.
    # (On the host: op by op in XLA each product would be a small compilation.)
    q = {n: getattr(params, n) for n in ("Qa", "Qb", "Qc", "Qd")}
    if is_concrete(q):
        Qa, Qb, Qc, Qd = (np.asarray(x) for x in q.values())
        rule = "> 0 (Qa Qd > Qb Qc: a positive-definite rope)"
        check("HoistParams Qa*Qd - Qb*Qc", Qa * Qd - Qb * Qc, rule, _positive)
        check(
            "HoistParams Qa*Qd - ((Qb+Qc)/2)^2",
            Qa * Qd - 0.25 * (Qb + Qc) ** 2,
            "> 0 (the symmetric stiffness of eq. (3) must be positive definite)",
            _positive,
        )
    if params.equaliser is not None:
        check_equaliser(params.equaliser)
