"""Newmark-beta and generalized-alpha time stepping of the constrained system (docs/model.md, "Time stepping").

The equations M Q'' + C Q' + K Q = F + G^T lambda, G Q = b(t) are enforced at t_{n+1}
with the matrices at t_{n+1}; positions satisfy the constraints exactly at every step.

Generalized-alpha (Chung & Hulbert 1993) is used in the form of Arnold & Bruls (2007,
Multibody Syst. Dyn. 18:185): besides the true acceleration A_n = Q''(t_n), which satisfies
the equation of motion at t_n, the step carries the algorithmic acceleration a_n of the
Newmark-type updates

    Q_{n+1} = Q_n + dt V_n + dt^2 ((1/2 - beta) a_n + beta a_{n+1})
    V_{n+1} = V_n + dt ((1 - gamma) a_n + gamma a_{n+1})
    (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) A_{n+1} + alpha_f A_n.

For a linear system with constant matrices this is exactly Chung-Hulbert's scheme, whose
equation of motion is balanced at the intermediate point, M [(1 - alpha_m) a_{n+1} + alpha_m a_n]
+ C [(1 - alpha_f) V_{n+1} + alpha_f V_n] + K [...] = F + G^T lambda (same amplification matrix,
spectral radius rho_inf at infinity); for time-varying matrices and loads it stays second
order, lambda is the physical multiplier at t_{n+1}, and with alpha_m = alpha_f (rho_inf = 1)
it reproduces average-acceleration Newmark to round-off (a_n = A_n). Eliminating a_{n+1}
gives the Newmark step for A_{n+1} with shifted predictors and the effective constants
beta' = beta (1 - alpha_f) / (1 - alpha_m), gamma' = gamma (1 - alpha_f) / (1 - alpha_m): the
same KKT system (M + gamma' dt C + beta' dt^2 K) A - G^T lambda = ..., solved by
`jaxhoist.kkt.solve_kkt`. Its matrix depends on the parameters, l, v, a and dt only, so
its factorisation (`jaxhoist.kkt.factor` of `step_matrix`) can be computed once and
passed in (``factor=``): shared by designs, Newton iterations and right-hand sides.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .assembly import Blocks, combine, stacked_load
from .constraints import ConstraintRows
from .kkt import solve_kkt


class Coefficients(NamedTuple):
    """Integrator constants; Newmark-beta is alpha_m = alpha_f = 0."""

    alpha_m: float
    alpha_f: float
    beta: float
    gamma: float

    @property
    def is_newmark(self) -> bool:
        return self.alpha_m == 0 and self.alpha_f == 0

    @property
    def beta_eff(self) -> float:
        """beta' = beta (1 - alpha_f) / (1 - alpha_m): Q_{n+1} = Qp' + beta' dt^2 A_{n+1}."""
        return self.beta * ((1.0 - self.alpha_f) / (1.0 - self.alpha_m))

    @property
    def gamma_eff(self) -> float:
        """gamma' = gamma (1 - alpha_f) / (1 - alpha_m): V_{n+1} = Vp' + gamma' dt A_{n+1}."""
        return self.gamma * ((1.0 - self.alpha_f) / (1.0 - self.alpha_m))


def newmark_coefficients(beta: float = 0.25, gamma: float = 0.5) -> Coefficients:
    """Newmark-beta (default: average acceleration, unconditionally stable, no dissipation)."""
    return Coefficients(0.0, 0.0, float(beta), float(gamma))


def alpha_coefficients(rho_inf: float) -> Coefficients:
    """Chung-Hulbert (1993) generalized-alpha constants for a spectral radius ``rho_inf`` in [0, 1] at infinity.

    alpha_m = (2 rho - 1) / (rho + 1), alpha_f = rho / (rho + 1), gamma = 1/2 - alpha_m + alpha_f,
    beta = (1 - alpha_m + alpha_f)^2 / 4: second order, unconditionally stable, with the
    high-frequency dissipation maximised for the given low-frequency one. rho_inf = 1 is
    average-acceleration Newmark (alpha_m = alpha_f = 1/2, beta = 1/4, gamma = 1/2).
    """
    rho = float(rho_inf)
    if not 0.0 <= rho <= 1.0:
        raise ValueError(f"rho_inf = {rho_inf!r} must be in [0, 1]")
    am = (2.0 * rho - 1.0) / (rho + 1.0)
    af = rho / (rho + 1.0)
    return Coefficients(am, af, 0.25 * (1.0 - am + af) ** 2, 0.5 - am + af)


def predict(Q, V, A, dt, beta, gamma):
    """Newmark predictors: the parts of Q_{n+1}, V_{n+1} known before A_{n+1}."""
    Qp = Q + dt * V + dt**2 * (0.5 - beta) * A
    Vp = V + dt * (1.0 - gamma) * A
    return Qp, Vp


def correct(Qp, Vp, A, dt, beta, gamma):
    """Q_{n+1} = Qp + beta dt^2 A_{n+1},  V_{n+1} = Vp + gamma dt A_{n+1}."""
    return Qp + beta * dt**2 * A, Vp + gamma * dt * A


def alpha_predict(Q, V, A, A_alg, dt, co: Coefficients):
    """Predictors Qp', Vp' with Q_{n+1} = Qp' + beta' dt^2 A_{n+1}, V_{n+1} = Vp' + gamma' dt A_{n+1}.

    ``A``: true acceleration at t_n, ``A_alg``: algorithmic acceleration a_n. Use with
    `step_acceleration` and `correct` at ``co.beta_eff``, ``co.gamma_eff``.
    Newmark (alpha_m = alpha_f = 0) is `predict` exactly.
    """
    Qp, Vp = predict(Q, V, A_alg, dt, co.beta, co.gamma)
    if co.is_newmark:
        return Qp, Vp
    h = (co.alpha_f * A - co.alpha_m * A_alg) / (1.0 - co.alpha_m)  # a_{n+1} = h + (1-af)/(1-am) A_{n+1}
    return Qp + co.beta * dt**2 * h, Vp + co.gamma * dt * h


def algorithmic_acceleration(A, A_alg, A1, co: Coefficients):
    """a_{n+1} from (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) A_{n+1} + alpha_f A_n."""
    if co.is_newmark:
        return A1
    # The form of alpha_predict's shift h: with alpha_m = alpha_f and a_n = A_n it is A1 exactly.
    h = (co.alpha_f * A - co.alpha_m * A_alg) / (1.0 - co.alpha_m)
    return h + ((1.0 - co.alpha_f) / (1.0 - co.alpha_m)) * A1


def compliance(stiffness, dt, beta):
    """Row compliance 1 / (s beta dt^2) that turns a blended row into a link of stiffness s.

    ``beta`` is the effective beta' of the step (beta itself for Newmark).
    """
    return 1.0 / (stiffness * beta * dt**2)


class Kinematics(NamedTuple):
    """The integrated quantities of one instant, each ``(D,)``.

    Attributes:
        Q: Displacements [m, rad].
        V: Velocities [m/s, rad/s].
        A: True accelerations Q''(t_n) (the equation of motion holds with them).
        A_alg: Algorithmic acceleration a_n of generalized-alpha (equal to A for Newmark).
    """

    Q: jnp.ndarray
    V: jnp.ndarray
    A: jnp.ndarray
    A_alg: jnp.ndarray


def combine_matrices(*terms):
    """Linear combination of ``(coefficient, matrix)`` pairs: ``Blocks`` or dense arrays."""
    if isinstance(terms[0][1], Blocks):
        return combine(*terms)
    return sum(c * B for c, B in terms)  # dense matrices (small reference systems, tests)


def step_matrix(system, dt, beta, gamma):
    """The step's matrix M + gamma dt C + beta dt^2 K (``Blocks`` or dense, like ``system``)."""
    M, C, K, _ = system
    return combine_matrices((1.0, M), (gamma * dt, C), (beta * dt**2, K))


def dynamic_load(system, V, Q, ck=None):
    """The load F - C V - K Q ``(D,)`` of the equation of motion [N, N m].

    ``ck``: optional rope blocks of [C | K] of one instant, no leading axes (``Blocks``
    systems, `jaxhoist.frames.load_blocks`): dense ``(k, 2N, 4N)``
    (`jaxhoist.assembly.load_matrix`: one dense product per rope) or stacked element blocks
    ``(k, n, 6, 12)`` (`jaxhoist.assembly.stacked_load`), told apart by their rank.
    """
    _, C, K, F = system
    if ck is None:
        return F - C @ V - K @ Q
    k = ck.shape[0]
    if ck.ndim == 4:  # stacked element blocks
        P = 2 * (2 * ck.shape[1] + 1)
        Vr, Qr = V[: k * P].reshape(k, P), Q[: k * P].reshape(k, P)
        rope = stacked_load(ck, Vr, Qr)
    else:  # dense blocks
        P = ck.shape[1]
        VQ = jnp.concatenate([V[: k * P].reshape(k, P), Q[: k * P].reshape(k, P)], axis=1)
        rope = jnp.einsum("kij,kj->ki", ck, VQ)
    return jnp.concatenate([F[: k * P] - rope.reshape(-1), F[k * P :] - C.conv @ V[k * P :] - K.conv @ Q[k * P :]])


def step_acceleration(system, rows: ConstraintRows, Qp, Vp, dt, beta, gamma, factor=None, load=None):
    """Solve for A_{n+1} and lambda_{n+1} given the predictors and the rows at t_{n+1}.

    Solves ``(M + gamma dt C + beta dt^2 K) A - G^T lambda = F - C Vp - K Qp`` with the
    blended rows ``G (Qp + beta dt^2 A) = b``. For generalized-alpha pass the predictors of
    `alpha_predict` and beta', gamma'.

    Args:
        system: ``(M, C, K, F)`` with ``Blocks`` (structured solve) or dense matrices.
        rows: Constraint rows at t_{n+1} (``rows.compliance`` built with this ``beta``).
        Qp: Displacement predictor ``(D,)``.
        Vp: Velocity predictor ``(D,)``.
        dt: Step [s].
        beta: Effective Newmark beta'.
        gamma: Effective Newmark gamma'.
        factor: Optional `jaxhoist.kkt.KKTFactor` of `step_matrix` (same dt,
            beta, gamma); None: formed here.
        load: Optional `dynamic_load` at (Vp, Qp); None: formed here.

    Returns:
        ``(A, lam)``: accelerations ``(D,)`` and multipliers ``(4k,)`` [N, N m].
    """
    target = (rows.b - rows.G @ Qp) / (beta * dt**2)
    A = step_matrix(system, dt, beta, gamma) if factor is None else factor
    return solve_kkt(A, dynamic_load(system, Vp, Qp) if load is None else load, rows._replace(b=target))


def step(system, rows: ConstraintRows, state: Kinematics, dt, co: Coefficients):
    """One constrained step t_n -> t_{n+1} with the matrices and rows at t_{n+1}.

    Args:
        system: ``(M, C, K, F)`` at t_{n+1}.
        rows: Constraint rows at t_{n+1}; ``rows.compliance`` built with ``co.beta_eff``.
        state: `Kinematics` at t_n.
        dt: Step [s].
        co: Integrator constants.

    Returns:
        ``(Kinematics at t_{n+1}, lam)``: lam the physical multipliers at t_{n+1} ``(4k,)``.
    """
    be, ge = co.beta_eff, co.gamma_eff
    Qp, Vp = alpha_predict(state.Q, state.V, state.A, state.A_alg, dt, co)
    A1, lam = step_acceleration(system, rows, Qp, Vp, dt, be, ge)
    Q1, V1 = correct(Qp, Vp, A1, dt, be, ge)
    return Kinematics(Q1, V1, A1, algorithmic_acceleration(state.A, state.A_alg, A1, co)), lam


def consistent_acceleration(system, rows: ConstraintRows, ddb, Q, V, dt, beta, factor=None):
    """Accelerations and multipliers consistent with (Q, V) at one instant (a restart).

    Exact rows use G A = d2b/dt2. A compliant row (0 < w < 1) uses the same implicit form as
    the step with Qp = Q, i.e. the link force at Q plus O(beta dt^2) of its rate: one code
    path, exact for the 0/1 masks of "hard" and "off". A restart also sets the algorithmic
    acceleration to this A.

    Args:
        system: ``(M, C, K, F)`` at the instant.
        rows: Constraint rows at the instant (``rows.b`` the positions' targets).
        ddb: d2b/dt2 ``(4k,)``.
        Q: Displacements ``(D,)``.
        V: Velocities ``(D,)``.
        dt: Step [s].
        beta: The step's effective beta'.
        factor: Optional `jaxhoist.kkt.KKTFactor` of M; None: M itself is solved with.

    Returns:
        ``(A, lam)``.
    """
    target = ddb - (rows.G @ Q - rows.b) / (beta * dt**2)
    return solve_kkt(system[0] if factor is None else factor, dynamic_load(system, V, Q), rows._replace(b=target))
