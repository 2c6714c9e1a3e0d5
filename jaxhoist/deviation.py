"""Drive deviation at the upper rope ends (eq. 25; docs/model.md, "Drive deviation")."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._pytree import Leaf, as_float, check, pytree_dataclass, set_field

#: The fields of `DriveDeviation`, in pytree order.
FIELDS = ("kappa_s", "lobes", "alpha", "xi")


@pytree_dataclass
class DriveDeviation:
    """Upper-end displacement e_i(t) of each rope from drum radius error and out-of-roundness.

        e_i = kappa_s_i R sin(n_i (l - l0) / R + alpha_i) + xi_i (l - l0)        (25)

    kappa_s [-] out-of-roundness amplitude relative to R, lobes n_i [-] (integers >= 0),
    alpha [rad] phase, xi [-] radius-error coefficient. Each is a scalar (all ropes) or a
    ``(k,)`` array (one value per rope); they are broadcast against the number of ropes at
    simulation time. Only a 2-d field ``(B, k)`` describes B designs for `jaxhoist.sweep`
    (a 1-d field is always per rope, never a batch).
    """

    kappa_s: Leaf = 0.0
    lobes: Leaf = 1.0
    alpha: Leaf = 0.0
    xi: Leaf = 0.0

    def __post_init__(self):
        for name in FIELDS:
            value = as_float(getattr(self, name), f"DriveDeviation.{name}")
            if value.ndim > 2:
                raise ValueError(
                    f"DriveDeviation.{name} has shape {tuple(value.shape)}; it must be a scalar, one value per "
                    "rope (k,), or (B, k) with a leading batch axis for jaxhoist.sweep"
                )
            set_field(self, name, value)
        check_values(self)

    @classmethod
    def paper(cls, xi: float = 0.001, kappa_s: float = 1e-3, n_ropes: int = 2) -> DriveDeviation:
        """The paper's case: out-of-roundness ``kappa_s`` on all drums, lobes n_i = i, alpha = 0,
        and radius error ``xi`` on the rope of `radius_error_rope` (rope 2; rope 1 of a
        single-rope hoist). Every field has the per-rope shape ``(n_ropes,)``, so that
        ``jax.vmap`` over it gives ``(B, n_ropes)`` batches."""
        k = n_ropes
        return cls(
            kappa_s=jnp.broadcast_to(jnp.asarray(kappa_s, dtype=jnp.float64), (k,)),
            lobes=jnp.arange(1, k + 1, dtype=jnp.float64),
            alpha=jnp.zeros((k,)),
            xi=radius_error_vector(xi, k),
        )

    def for_ropes(self, k: int) -> DriveDeviation:
        """Copy with every field broadcast to shape ``(k,)`` (a clear error if impossible)."""
        out = {}
        for name in FIELDS:
            value = getattr(self, name)
            if value.ndim == 1 and value.shape[0] != k:
                raise ValueError(f"DriveDeviation.{name} has {value.shape[0]} values but the hoist has {k} ropes")
            out[name] = jnp.broadcast_to(value, (k,))
        obj = object.__new__(DriveDeviation)
        for name, value in out.items():
            set_field(obj, name, value)
        return obj

    def displacement(self, length, velocity, acceleration, l0, R):
        """e, de/dt, d2e/dt2 of each rope [m, m/s, m/s^2], each of shape ``(k,)``.

        Exact derivatives by the chain rule through l(t): with p = n (l - l0)/R + alpha,
        de/dt = (kappa_s n cos p + xi) v and
        d2e/dt2 = (kappa_s n cos p + xi) a - kappa_s n^2 sin p v^2 / R.
        """
        s = length - l0
        p = self.lobes * s / R + self.alpha
        e = self.kappa_s * R * jnp.sin(p) + self.xi * s
        slope = self.kappa_s * self.lobes * jnp.cos(p) + self.xi
        de = slope * velocity
        dde = slope * acceleration - self.kappa_s * self.lobes**2 * jnp.sin(p) * velocity**2 / R
        return e, de, dde

    def excitation_frequencies(self, velocity, R):
        """f_i = n_i v / (2 pi R) [Hz] (Figure 8), shape ``(..., k)`` for ``velocity`` ``(...)``."""
        return self.lobes * jnp.asarray(velocity)[..., None] / (2.0 * jnp.pi * R)

    def to_dict(self) -> dict:
        """Plain-Python dictionary (lists for per-rope fields), e.g. for JSON metadata."""
        return {name: np.asarray(getattr(self, name)).tolist() for name in FIELDS}


def check_values(dev: DriveDeviation) -> None:
    """Validate the values of every field, of any shape (batched included); skipped when traced."""
    check("DriveDeviation.kappa_s", dev.kappa_s, ">= 0", lambda x: x >= 0)
    check("DriveDeviation.lobes", dev.lobes, "integers >= 0", lambda x: (x >= 0) & (x == np.round(x)))
    check("DriveDeviation.alpha", dev.alpha, "finite [rad]", lambda x: x == x)
    check("DriveDeviation.xi", dev.xi, "finite and > -1", lambda x: x > -1)


def radius_error_rope(n_ropes: int) -> int:
    """Index of the rope that carries the paper's radius error: rope 2 (index 1), or rope 1 of a
    single-rope hoist. The one rule used by `DriveDeviation.paper`, the design tools and
    the CLI."""
    return 1 if n_ropes > 1 else 0


def radius_error_vector(xi, n_ropes: int) -> jnp.ndarray:
    """``(n_ropes,)`` radius-error coefficients: ``xi`` on `radius_error_rope`, 0 elsewhere."""
    return (
        jnp.zeros((n_ropes,), dtype=jnp.float64).at[radius_error_rope(n_ropes)].set(jnp.asarray(xi, dtype=jnp.float64))
    )
