"""Tension equaliser: one hydraulic cylinder per rope between its end and the conveyance, all on
one circuit (docs/equaliser.md).

Cylinder i adds a DOF y_i [m] after the conveyance's three: the rope end sits y_i below its
rigid attachment point, u_{i,2n} = u_c + s_i d phi_c + y_i (downward positive, like every
displacement). The rows it adds, after the 4k rope rows of `jaxhoist.constraints`:

  ``4k``              volume      sum_i A_i y_i = 0 (multiplier: the circuit pressure p [Pa]);
                      compliant with a finite ``circuit_stiffness``
  ``[4k+1, 5k+1)``    end stop    y_i = sigma_i stroke_i, active while sigma_i = +-1 (stop mask)

The piston of cylinder i carries an inertance m_p on y_i' (piston, rod and the oil moving in
its line) and a linear damper c on y_i' (the line's flow resistance R: c = R A_i^2); its
equation is m_p y_i'' + c y_i' = A_i p - lambda_i + nu_i (lambda_i the rope's bottom tension,
nu_i the stop's reaction), so in equilibrium every rope carries T_i = p A_i.

The stop law (`new_stops`) mirrors the slack law: a free piston that passes +-stroke
engages its stop (a plastic impact, projected like a re-tightening rope, then a restart); an
engaged stop releases when its reaction would pull. This module holds the pytree and the law;
`jaxhoist.stepping` applies it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ._pytree import Leaf, as_float, check, pytree_dataclass, set_field

#: Per-cylinder fields: scalars (every cylinder) or ``(k,)`` arrays, stored ``(k,)`` in params.
CYLINDER_FIELDS = ("stroke", "area", "damping", "piston_mass")
#: All fields, in pytree order (``circuit_stiffness`` is a scalar, or None: incompressible).
FIELDS = (*CYLINDER_FIELDS, "circuit_stiffness")
#: Defaults: cylinder area [m^2], damping [N s/m], piston inertance [kg].
DEFAULT_AREA = 0.01
DEFAULT_DAMPING = 1e5
DEFAULT_PISTON_MASS = 100.0
#: A stroke [m] no drive deviation reaches: `unlimited` (stops never engage).
UNLIMITED_STROKE = 1e9
#: A free piston engages its stop when |y_i| > stroke_i (1 + CONTACT_RTOL).
CONTACT_RTOL = 1e-9

_RULES = {
    "stroke": ("> 0 [m]", lambda x: x > 0),
    "area": ("> 0 [m^2]", lambda x: x > 0),
    "damping": (">= 0 [N s/m]", lambda x: x >= 0),
    "piston_mass": ("> 0 [kg] (a massless piston makes the mass matrix singular)", lambda x: x > 0),
    "circuit_stiffness": ("None (incompressible) or > 0 [N/m]", lambda x: x > 0),
}


@pytree_dataclass
class Equaliser:
    """Hydraulic tension equaliser: per-rope cylinders on one circuit. SI units.

    Attributes:
        stroke: Half-stroke [m]: the end stops sit at y_i = +-stroke (required).
        area: Piston area A_i [m^2] (default 0.01, equal cylinders). In equilibrium the ropes
            carry tensions in the ratio of the areas, T_i = p A_i.
        damping: Linear damper c [N s/m] on each piston's velocity y_i' (force -c y_i' on the
            piston; default 1e5): the flow resistance R [Pa s/m^3] of the line from cylinder i
            to the common manifold, c = R A_i^2.
        piston_mass: Inertance m_p [kg] on y_i' (piston, rod, moving oil; default 100 kg).
        circuit_stiffness: None (incompressible oil: sum_i A_i y_i = 0 exactly) or the oil's
            stiffness k_h [N/m] against a common displacement of every piston,
            k_h = B (sum_i A_i)^2 / V (bulk modulus B [Pa], circuit volume V [m^3]; see
            `circuit_stiffness_of`).

    Each per-cylinder field is a scalar or ``(k,)``; `jaxhoist.HoistParams` broadcasts
    them to ``(k,)``. As with rope fields, ``(B, k)`` describes B designs for
    `jaxhoist.sweep` (build them with ``jax.vmap`` over ``params.replace(...)``).
    """

    stroke: Leaf
    area: Leaf = DEFAULT_AREA
    damping: Leaf = DEFAULT_DAMPING
    piston_mass: Leaf = DEFAULT_PISTON_MASS
    circuit_stiffness: Leaf | None = None

    def __post_init__(self):
        for name in FIELDS:
            value = getattr(self, name)
            if value is None and name == "circuit_stiffness":
                continue
            value = as_float(value, f"Equaliser.{name}")
            if value.ndim > (0 if name == "circuit_stiffness" else 2):
                raise ValueError(
                    f"Equaliser.{name} has shape {tuple(value.shape)}; it must be a scalar"
                    + ("" if name == "circuit_stiffness" else " or one value per cylinder (k,)")
                )
            set_field(self, name, value)
        check_values(self)

    def for_cylinders(self, k: int) -> Equaliser:
        """Copy with every per-cylinder field broadcast to ``(k,)`` (a clear error if impossible)."""
        obj = object.__new__(Equaliser)
        for name in FIELDS:
            value = getattr(self, name)
            if name in CYLINDER_FIELDS:
                if value.ndim >= 1 and value.shape[-1] != k:
                    raise ValueError(f"Equaliser.{name} has {value.shape[-1]} values but the hoist has {k} ropes")
                value = value if value.ndim >= 1 else jnp.broadcast_to(value, (k,))
            set_field(obj, name, value)
        return obj

    def to_dict(self) -> dict:
        """Plain-Python dictionary (lists per cylinder; ``circuit_stiffness`` left out when None)."""
        out = {name: np.asarray(getattr(self, name)).tolist() for name in CYLINDER_FIELDS}
        if self.circuit_stiffness is not None:
            out["circuit_stiffness"] = float(self.circuit_stiffness)
        return out


def check_values(eq: Equaliser) -> None:
    """Validate every field (any shape, batched included); skipped when traced."""
    for name, (rule, ok) in _RULES.items():
        value = getattr(eq, name)
        if value is not None:
            check(f"Equaliser.{name}", value, rule, ok)


def circuit_stiffness_of(bulk_modulus, volume, areas):
    """Oil stiffness k_h = B (sum_i A_i)^2 / V [N/m] of a circuit of ``volume`` V [m^3] (oil,
    hoses, cylinder chambers) with effective bulk modulus B [Pa] and pistons ``areas`` [m^2]."""
    return bulk_modulus * jnp.sum(jnp.asarray(areas, dtype=jnp.float64)) ** 2 / volume


def unlimited(params):
    """``params`` with the equaliser's stops moved out of reach (`UNLIMITED_STROKE`).

    With them the model stays linear in the drive deviation (tight ropes), which the design
    tools use to size the stroke. ``params`` without an equaliser are returned unchanged.
    """
    eq = params.equaliser
    if eq is None:
        return params
    return params.replace(equaliser=eq.replace(stroke=jnp.full_like(eq.stroke, UNLIMITED_STROKE)))


# --- the rows, blocks and law used by the solver core -----------------------------------------


def small_blocks(eq: Equaliser):
    """Diagonal M, C, K ``(k, k)`` and load ``(k,)`` on the piston DOFs y_1..y_k."""
    zero = jnp.zeros_like(eq.piston_mass)
    return jnp.diag(eq.piston_mass), jnp.diag(eq.damping), jnp.diag(zero), zero


def reference_pressure(params) -> jnp.ndarray:
    """Static circuit pressure p0 = m_c g / sum_i A_i [Pa] (equilibrium at y = 0)."""
    return params.m_c * params.g / jnp.sum(params.equaliser.area)


def volume_compliance(params) -> jnp.ndarray | None:
    """Position-level compliance (sum_i A_i)^2 / k_h [m^3/Pa] of the volume row (None: exact)."""
    eq = params.equaliser
    if eq.circuit_stiffness is None:
        return None
    return jnp.sum(eq.area) ** 2 / eq.circuit_stiffness


def extra_targets(params) -> jnp.ndarray:
    """Right-hand sides ``(1 + k,)`` of the volume and stop rows with every stop free.

    The volume row reads sum A y = b - c_v p (c_v: `volume_compliance`), so b = c_v p0
    makes y = 0 the static state; stop targets are set per state by `with_stops`.
    """
    k = params.n_ropes
    c_v = volume_compliance(params)
    b_vol = jnp.zeros(()) if c_v is None else c_v * reference_pressure(params)
    return jnp.concatenate([b_vol[None], jnp.zeros(k)])


def with_stops(params, b, stop):
    """Row targets ``b`` ``(5k + 1,)`` with the stop rows set to sigma_i stroke_i."""
    k = params.n_ropes
    return b.at[4 * k + 1 :].set(stop * params.equaliser.stroke)


def extra_weights(params, stop, exact_only: bool = False):
    """Blending weights ``(1 + k,)`` of the volume row and the stops (|sigma_i|).

    A compressible circuit's volume row is a compliant link (weight 1/2 with the compliance of
    `extra_compliance`); ``exact_only`` (impact projections) drops it instead (weight 0:
    the oil spring does not constrain velocities).
    """
    w_vol = 1.0 if params.equaliser.circuit_stiffness is None else (0.0 if exact_only else 0.5)
    return jnp.concatenate([jnp.full((1,), w_vol), jnp.abs(stop)])


def extra_compliance(params, scale) -> jnp.ndarray:
    """Compliances ``(1 + k,)`` of the extra rows: the volume row's (`volume_compliance`
    divided by ``scale``: beta' dt^2 for acceleration-level step rows, 1 for a static solve),
    1 for the stops (unused while engaged; lam = 0 while free)."""
    k = params.n_ropes
    c_v = volume_compliance(params)
    c_vol = jnp.ones(()) if c_v is None else c_v / scale
    return jnp.concatenate([c_vol[None], jnp.ones(k)])


def new_stops(params, y, stop, force):
    """Stop mask ``(k,)`` in {-1, 0, +1} after a step (the stop law).

    An engaged stop releases when its reaction ``force`` (on the piston, along +y) would pull
    the piston onto the stop (sigma force > 0); a free piston past a stop (|y_i| > stroke_i,
    beyond round-off: `CONTACT_RTOL`) engages it (sigma = sign y_i). With incompressible
    oil at most k - 1 stops are engaged (the volume row then fixes the last piston): when more
    would engage, those furthest past their stop (relative to the stroke) go first, ties to
    the lower index.

    Args:
        params: Hoist parameters with an equaliser. y: Piston displacements ``(k,)`` [m].
        stop: Stop mask before the step ``(k,)``. force: Stop-row multipliers ``(k,)`` [N].
    """
    eq = params.equaliser
    k = params.n_ropes
    kept = jnp.where(stop * force > 0.0, 0.0, stop)
    # Past the stop by more than round-off (a piston the volume row holds at +-S is not past it).
    over = (stop == 0.0) & (jnp.abs(y) > eq.stroke * (1.0 + CONTACT_RTOL))
    if eq.circuit_stiffness is None:
        score = jnp.where(over, jnp.abs(y) / eq.stroke, -1.0)
        idx = jnp.arange(k)
        ahead = (score[None, :] > score[:, None]) | ((score[None, :] == score[:, None]) & (idx[None, :] < idx[:, None]))
        rank = jnp.sum(ahead & over[None, :], axis=1)
        over = over & (rank < (k - 1) - jnp.sum(kept != 0.0))
    return jnp.where(over, jnp.sign(y), kept)


def extra_residual(params, G, Q, stop):
    """Largest residual [m] of the exact extra rows: the volume row over sum_i A_i (incompressible),
    the engaged stops."""
    k = params.n_ropes
    eq = params.equaliser
    r = G[4 * k :] @ Q - with_stops(params, jnp.zeros(G.shape[0]), stop)[4 * k :]
    vol = jnp.abs(r[0]) / jnp.sum(eq.area) if eq.circuit_stiffness is None else 0.0
    return jnp.maximum(vol, jnp.max(jnp.where(stop != 0.0, jnp.abs(r[1:]), 0.0)))


# --- outputs ---------------------------------------------------------------------------------


def stroke_reserve(res, params) -> jnp.ndarray:
    """Unused stroke stroke_i - max_t |y_i| [m] of each cylinder, ``(..., k)`` (0: at a stop).

    Args:
        res: A `jaxhoist.Result` of a run with an equaliser (``equaliser_stroke``
            ``(..., steps, k)``). params: Its `jaxhoist.HoistParams`.
    """
    y = _strokes(res)
    return params.equaliser.stroke - jnp.max(jnp.abs(y), axis=-2)


def peak_stroke(res) -> jnp.ndarray:
    """Largest |y_i| over time and cylinders [m], shape: the batch axes."""
    return jnp.max(jnp.abs(_strokes(res)), axis=(-2, -1))


def first_stop_time(res, params, rtol: float = 1e-9) -> jnp.ndarray:
    """Time [s] of the first recorded sample with a cylinder at its stop (|y_i| >= stroke_i
    within ``rtol``); NaN when no cylinder reaches one. Shape: the batch axes.

    At sample resolution (``record_every`` steps); a stop holds y_i = +-stroke_i exactly.
    """
    y = _strokes(res)
    at = jnp.any(jnp.abs(y) >= params.equaliser.stroke[..., None, :] * (1.0 - rtol), axis=-1)
    t = jnp.take_along_axis(res.t, jnp.argmax(at, axis=-1)[..., None], axis=-1)[..., 0]
    return jnp.where(jnp.any(at, axis=-1), t, jnp.nan)


def _strokes(res):
    y = getattr(res, "equaliser_stroke", None)
    if y is None:
        raise ValueError("the result has no equaliser_stroke: the run had no equaliser (HoistParams.equaliser)")
    return y
