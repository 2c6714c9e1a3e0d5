"""Newmark-beta time stepping of the constrained system (MODEL.md sections 4-5).

The equations M Q'' + C Q' + K Q = F + G^T lambda, G Q = b(t) are enforced at t_{n+1}
with the matrices at t_{n+1}; positions satisfy the constraints exactly at every step.
"""
from __future__ import annotations

import jax.numpy as jnp

from .assembly import combine
from .constraints import solve_kkt


def predict(Q, V, A, dt, beta, gamma):
    """Newmark predictors: the parts of Q_{n+1}, V_{n+1} known before A_{n+1}."""
    Qp = Q + dt * V + dt**2 * (0.5 - beta) * A
    Vp = V + dt * (1.0 - gamma) * A
    return Qp, Vp


def correct(Qp, Vp, A, dt, beta, gamma):
    """Q_{n+1} = Qp + beta dt^2 A_{n+1},  V_{n+1} = Vp + gamma dt A_{n+1}."""
    return Qp + beta * dt**2 * A, Vp + gamma * dt * A


def compliance(stiffness, dt, beta):
    """Row compliance 1 / (s beta dt^2) that turns a blended row into a link of stiffness s."""
    return 1.0 / (stiffness * beta * dt**2)


def step_acceleration(system, G, b, weights, comp, Qp, Vp, dt, beta, gamma):
    """Solve for A_{n+1} and lambda_{n+1} given the predictors and b = b(t_{n+1}).

        (M + gamma dt C + beta dt^2 K) A - G^T lambda = F - C Vp - K Qp
        blended rows:  G (Qp + beta dt^2 A) = b
    """
    M, C, K, F = system
    Keff = combine((1.0, M), (gamma * dt, C), (beta * dt**2, K))
    return solve_kkt(Keff, F - C @ Vp - K @ Qp, G, weights, comp, (b - G @ Qp) / (beta * dt**2))


def consistent_acceleration(system, G, b, ddb, weights, comp, Q, V, dt, beta):
    """Accelerations and multipliers consistent with (Q, V) at one instant (a restart).

    Exact rows use G A = d2b/dt2. A compliant row (0 < w < 1) uses the same implicit form
    as the step with Qp = Q, i.e. the link force at Q plus O(beta dt^2) of its rate: this
    keeps one code path and is exact for the 0/1 masks of "hard" and "off".
    """
    M, C, K, F = system
    return solve_kkt(M, F - C @ V - K @ Q, G, weights, comp, ddb - (G @ Q - b) / (beta * dt**2))
