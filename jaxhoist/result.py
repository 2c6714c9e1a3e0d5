"""The recorded response of a simulation (`Result`) and its divergence checks."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: A run is untrustworthy when a tension exceeds this multiple of the largest static tension.
DIVERGENCE_FACTOR = 1e3


class Result(NamedTuple):
    """Recorded response; ``steps`` = recorded samples (t = 0 included). SI units.

    Batched results (from `jaxhoist.sweep`) carry leading batch axes on every field.

    Attributes:
        t: ``(steps,)`` time [s].
        length: ``(steps,)`` rope length l(t) [m].
        tension_bottom: ``(steps, k)`` total (static + dynamic) tension at x = l [N]
            (eqs. 4, 6, from the strain).
        tension_top: ``(steps, k)`` tension at x = 0 [N] (reaction of the upper-end row).
        torque_top: ``(steps, k)`` torque at x = 0 [N m] (eq. 7; reaction).
        torque_bottom: ``(steps, k)`` torque at x = l [N m] (eqs. 5, 7).
        conveyance_disp: ``(steps, 3)`` u_c [m], theta_c [rad], phi_c [rad], dynamic (from the
            static state).
        conveyance_acc: ``(steps, 3)`` their second derivatives [m/s^2, rad/s^2]; d2u_c/dt2 is
            relative to the hoisting motion (absolute: a(t) + d2u_c/dt2). True accelerations
            (the equation of motion holds with them), also under "generalized_alpha".
        slack: ``(steps, k)`` bool, attachment inactive (mask < 1/2).
        mask: ``(steps, k)`` attachment weight in [0, 1].
        deviation: ``(steps, k)`` upper-end displacement e_i(t) [m].
        constraint_residual: ``(steps,)`` max |G Q - b| over the exact rows [m or rad].
        valid: ``(steps,)`` bool: the state is finite and every tension within
            ``DIVERGENCE_FACTOR`` x the largest static tension; see `status`.
        equaliser_stroke: ``(steps, k)`` displacement y_i of each equaliser cylinder [m]
            (the rope end below its rigid attachment point; +-stroke at the end stops), or None
            without an equaliser. See `jaxhoist.equaliser.stroke_reserve` and
            `jaxhoist.equaliser.first_stop_time`.
    """

    t: jnp.ndarray
    length: jnp.ndarray
    tension_bottom: jnp.ndarray
    tension_top: jnp.ndarray
    torque_top: jnp.ndarray
    torque_bottom: jnp.ndarray
    conveyance_disp: jnp.ndarray
    conveyance_acc: jnp.ndarray
    slack: jnp.ndarray
    mask: jnp.ndarray
    deviation: jnp.ndarray
    constraint_residual: jnp.ndarray
    valid: jnp.ndarray
    equaliser_stroke: jnp.ndarray | None = None

    @property
    def status(self) -> jnp.ndarray:
        """0 when every sample is trustworthy, 1 when the run diverged; shape: the batch axes."""
        return jnp.where(jnp.all(self.valid, axis=-1), 0, 1)

    @property
    def first_bad_time(self) -> jnp.ndarray:
        """Time [s] of the first untrustworthy sample; NaN when the run is valid throughout."""
        bad = ~self.valid
        t_bad = jnp.take_along_axis(self.t, jnp.argmax(bad, axis=-1)[..., None], axis=-1)[..., 0]
        return jnp.where(jnp.any(bad, axis=-1), t_bad, jnp.nan)

    def to_csv(self, path, **kwargs):
        """Write this (single-design) result as CSV; see `jaxhoist.export.to_csv`."""
        from .export import to_csv

        return to_csv(self, path, **kwargs)

    def to_xarray(self, case: dict | None = None):
        """This result as an ``xarray.Dataset``; see `jaxhoist.export.to_xarray`."""
        from .export import to_xarray

        return to_xarray(self, case)


def bad_samples(res: Result) -> np.ndarray:
    """Boolean ``(steps,)`` of a concrete single result: invalid or any non-finite field."""
    bad = ~np.asarray(res.valid)
    for value in res:
        arr = np.asarray(value)
        if arr.dtype.kind == "f":
            bad |= ~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)
    return bad


def raise_if_diverged(res: Result) -> None:
    """Raise ``FloatingPointError`` naming the first untrustworthy time of a concrete result.

    Raises:
        FloatingPointError: When any sample is invalid or non-finite.
    """
    bad = bad_samples(res)
    if bad.any():
        t_bad = float(np.asarray(res.t)[np.argmax(bad)])
        raise FloatingPointError(
            f"simulation diverged at t = {t_bad:.6g} s (non-finite state or tension "
            f"beyond {DIVERGENCE_FACTOR:g} x the static load)"
        )


#: Fields whose derivatives a diverged run poisons (see `guard_gradients`).
DIFFERENTIABLE_FIELDS = (
    "tension_bottom",
    "tension_top",
    "torque_top",
    "torque_bottom",
    "conveyance_disp",
    "conveyance_acc",
    "mask",
    "deviation",
    "constraint_residual",
    "equaliser_stroke",
)


@jax.custom_jvp
def nan_tangent_unless(x, ok):
    """``x`` unchanged; its derivative becomes NaN unless ``ok`` (a boolean scalar)."""
    return x


@nan_tangent_unless.defjvp
def _nan_tangent_unless_jvp(primals, tangents):
    x, ok = primals
    tx, _ = tangents
    # Linear in the tangent, so reverse mode transposes it: a NaN cotangent for a bad run.
    return x, tx * jnp.where(ok, 1.0, jnp.nan)


def guard_gradients(res: Result) -> Result:
    """``res`` with the same values, whose derivatives are NaN when any sample is invalid.

    A gradient through a diverged run (or one started from a non-finite input) would be a
    finite but meaningless number; this makes it NaN instead. Values are untouched, so a
    batch keeps its diagnostics (``status``, ``first_bad_time``).
    """
    ok = jnp.all(res.valid)
    return res._replace(
        **{
            name: nan_tangent_unless(getattr(res, name), ok)
            for name in DIFFERENTIABLE_FIELDS
            if getattr(res, name) is not None
        }
    )
