"""Verification problems: manufactured solutions on the moving domain and the discrete energy.

Method of manufactured solutions (MMS): pick smooth u(x, t), theta(x, t) on 0 <= x <= l(t),
compute by automatic differentiation the forcing that makes them exact solutions of the
strong form (docs/formulation.md, eq. S1-S2)

    rho (a + D2u/Dt2)  = d/dx (T_c + S_u) + rho g + f_u,
    J D2theta/Dt2      = d/dx (M_c + S_th)        + f_th,
    S_u  = Qa eps + Qb phi + zeta_u  (Qa D eps/Dt + Qb D phi/Dt),   eps = u_x, phi = theta_x,
    S_th = Qc eps + Qd phi + zeta_th (Qc D eps/Dt + Qd D phi/Dt),   D/Dt = d/dt + v d/dx,

with the prescribed upper end u(0, t), theta(0, t) (the constraint rows of the simulator) and
the lower end x = l loaded by the manufactured end tension T_c(l) + S_u(l) and torque
M_c(l) + S_th(l) (the attachment rows are switched off: weight 0). The discrete model of either
formulation (``jaxhoist.assembly.assemble``) is stepped with the simulator's own constrained
Newmark step (``jaxhoist.newmark``) and its nodal values are compared with u, theta at the
(moving) nodes. A formulation consistent with the strong form converges at the rates of the
elements and of Newmark; an inconsistent one converges to something else (the error stalls).

Energy: for a frozen length the discrete energy E = V^T M V / 2 + Q^T K Q / 2 - F^T Q obeys,
under average-acceleration Newmark and exactly (round-off) for symmetric M, K and constant
constraints, E_{n+1} - E_n = -dt Vbar^T C Vbar with Vbar = (V_n + V_{n+1}) / 2.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import constraints as cons
from ._pytree import Leaf, pytree_dataclass, static_field
from .assembly import Layout, assemble, integral_basis, node_sum
from .elements import gauss_legendre, shape
from .frames import frame, prepare
from .newmark import Kinematics, consistent_acceleration, newmark_coefficients
from .newmark import step as newmark_step
from .params import ROPE_FIELDS
from .stepping import initial_state, step

MANUFACTURED_KINDS = ("wave", "quadratic")


@pytree_dataclass
class Manufactured:
    """A manufactured solution on a rope of length l(t) = l0 + v0 t + a0 t^2 / 2 (every rope
    gets the same one). ``kind`` (static) picks the fields, with w = 2 pi frequency_hz:

    - "wave": u = U sin(2 pi x / 40 m - w t + 0.3), theta = Theta cos(2 pi x / 50 m + w t);
      travelling waves no quadratic element represents exactly (for convergence in n);
    - "quadratic": u = U (X^2 sin w t + X cos w t), theta = Theta (X^2 cos w t - X sin w t),
      X = x / 30 m; quadratic in x at every t, so the three-node elements represent it exactly
      and a consistent formulation's semi-discrete equations hold exactly: only the
      time-stepping error remains (for convergence in dt).

    l0 [m], v0 [m/s], a0 [m/s^2], amplitude_u U [m], amplitude_theta Theta [rad], frequency_hz.
    """

    kind: str = static_field(default="wave")
    l0: Leaf = 30.0
    v0: Leaf = 0.0
    a0: Leaf = 0.0
    amplitude_u: Leaf = 1e-3
    amplitude_theta: Leaf = 0.05
    frequency_hz: Leaf = 20.0

    def __post_init__(self):
        if self.kind not in MANUFACTURED_KINDS:
            raise ValueError(f"Manufactured.kind = {self.kind!r} is invalid; it must be one of {MANUFACTURED_KINDS}")

    def kinematics(self, t):
        """l [m], v [m/s], a [m/s^2] at t [s]."""
        return self.l0 + self.v0 * t + 0.5 * self.a0 * t**2, self.v0 + self.a0 * t, self.a0 + 0.0 * t

    def u(self, x, t):
        """Longitudinal displacement [m] at x [m], t [s]."""
        w, U = 2 * jnp.pi * self.frequency_hz, self.amplitude_u
        if self.kind == "wave":
            return U * jnp.sin(2 * jnp.pi * x / 40.0 - w * t + 0.3)
        X = x / 30.0
        return U * (X**2 * jnp.sin(w * t) + X * jnp.cos(w * t))

    def theta(self, x, t):
        """Torsional angle [rad] at x [m], t [s]."""
        w, Th = 2 * jnp.pi * self.frequency_hz, self.amplitude_theta
        if self.kind == "wave":
            return Th * jnp.cos(2 * jnp.pi * x / 50.0 + w * t)
        X = x / 30.0
        return Th * (X**2 * jnp.cos(w * t) - X * jnp.sin(w * t))


def wave(**kwargs) -> Manufactured:
    """``Manufactured(kind="wave", **kwargs)``."""
    return Manufactured(kind="wave", **kwargs)


def quadratic(**kwargs) -> Manufactured:
    """``Manufactured(kind="quadratic", **kwargs)``."""
    return Manufactured(kind="quadratic", **kwargs)


def _d(f, arg):
    return jax.grad(f, argnums=arg)


def _strong_form(sol: Manufactured, rope, params, t):
    """Distributed forcing f_u(x), f_th(x) and the lower-end loads (T(l), M(l)) at time t."""
    l, v, a = sol.kinematics(t)
    rho, J, Qa, Qb, Qc, Qd = (rope[k] for k in ("rho", "J", "Qa", "Qb", "Qc", "Qd"))
    zu, zt = rope["zeta_u"], rope["zeta_th"]
    g, T0 = params.g, params.m_c * params.g / params.n_ropes

    def material2(f):  # D2f/Dt2 = f_tt + 2 v f_xt + a f_x + v^2 f_xx
        fx = _d(f, 0)
        return lambda x: _d(_d(f, 1), 1)(x, t) + 2 * v * _d(fx, 1)(x, t) + a * fx(x, t) + v**2 * _d(fx, 0)(x, t)

    def strain_and_rate(f):  # f_x and D f_x / Dt = f_xt + v f_xx
        fx = _d(f, 0)
        return lambda x: fx(x, t), lambda x: _d(fx, 1)(x, t) + v * _d(fx, 0)(x, t)

    eps, deps = strain_and_rate(sol.u)
    phi, dphi = strain_and_rate(sol.theta)

    def S_u(x):
        return Qa * eps(x) + Qb * phi(x) + zu * (Qa * deps(x) + Qb * dphi(x))

    def S_th(x):
        return Qc * eps(x) + Qd * phi(x) + zt * (Qc * deps(x) + Qd * dphi(x))

    Du2, Dth2 = material2(sol.u), material2(sol.theta)
    # d/dx T_c = -rho g and d/dx M_c = -rho g Qc / Qa (eqs. 4-5) cancel or remain in the forcing.
    f_u = lambda x: rho * (a + Du2(x)) - jax.grad(S_u)(x)
    f_th = lambda x: J * Dth2(x) + rho * g * Qc / Qa - jax.grad(S_th)(x)
    return f_u, f_th, T0 + S_u(l), T0 * Qc / Qa + S_th(l), l


def _rope_load(f, l, n, order=6):
    """∫N^T f dx over one rope's elements, assembled ``(2n+1,)`` (order-point Gauss per element)."""
    pts, wts = gauss_legendre(order)
    N = jax.vmap(lambda s: shape(s)[0])(pts)  # (q, 3)
    x = (jnp.arange(n)[:, None] + pts[None, :]) * l / n  # (n, q)
    vals = jax.vmap(jax.vmap(f))(x)
    return node_sum(jnp.einsum("q,qa,jq->ja", wts, N, vals) * (l / n))


def _manufactured_forcing(params, sol, n, t):
    """Extra load on every rope DOF ``(k * 2N,)``: distributed forcing plus the end loads."""
    ropes = {name: getattr(params, name) for name in ROPE_FIELDS}

    def one(rope):
        f_u, f_th, T_l, M_l, l = _strong_form(sol, rope, params, t)
        Fu = _rope_load(f_u, l, n).at[-1].add(T_l)
        Fth = _rope_load(f_th, l, n).at[-1].add(M_l)
        return jnp.concatenate([Fu, Fth])

    return jax.vmap(one)(ropes).reshape(-1)


def _exact_state(sol, layout, t):
    """Nodal values of the manufactured fields at the moving nodes x_m = m l(t) / 2n, ``(D,)``."""
    l, _, _ = sol.kinematics(t)
    x = jnp.arange(layout.nodes) * l / (2 * layout.n)
    rope = jnp.concatenate([jax.vmap(lambda xi: sol.u(xi, t))(x), jax.vmap(lambda xi: sol.theta(xi, t))(x)])
    return jnp.concatenate([jnp.tile(rope, layout.k), jnp.zeros(3)])


class MMSError(NamedTuple):
    """Largest nodal errors over the run, relative to the largest |u|, |theta| of the solution."""

    u: Leaf
    theta: Leaf

    @property
    def max(self):
        return jnp.maximum(self.u, self.theta)


def manufactured_error(
    params,
    sol: Manufactured,
    formulation: str,
    n_elements: int,
    dt: float,
    t_end: float,
    beta: float = 0.25,
    gamma: float = 0.5,
) -> MMSError:
    """Run the manufactured problem in ``formulation`` and return the relative nodal errors.

    Uses the simulator's assembly, constraint matrix and constrained Newmark step; only the
    load (the manufactured forcing) and the active rows (upper ends only) differ.
    """
    steps = int(round(t_end / dt))
    if steps < 1 or abs(steps * dt - t_end) > 1e-9 * t_end:
        raise ValueError(f"t_end = {t_end:g} s must be a positive whole number of steps of dt = {dt:g} s")
    return _manufactured_error(params, sol, formulation, n_elements, jnp.float64(dt), steps, beta, gamma)


def _manufactured_error_impl(params, sol, formulation, n, dt, steps, beta, gamma):
    k = params.n_ropes
    layout = Layout(k, n)
    G = cons.matrix(params, layout)
    basis = integral_basis(n)
    w = jnp.concatenate([jnp.ones(2 * k), jnp.zeros(2 * k)])  # upper ends only
    comp = jnp.ones(4 * k)
    P = layout.per_rope

    def top(t):
        return cons.rhs(jnp.full((k,), sol.u(0.0, t))).at[k : 2 * k].set(sol.theta(0.0, t))

    def forced_frame(t):
        l, v, a = sol.kinematics(t)
        system = assemble(params, l, v, a, n, basis, formulation)
        F = system.F.at[: k * P].add(_manufactured_forcing(params, sol, n, t)).at[k * P :].set(0.0)
        return system._replace(F=F), cons.ConstraintRows(G, top(t), w, comp)

    exact = lambda t: _exact_state(sol, layout, t)
    ddtop = jax.jacfwd(jax.jacfwd(top))
    sys0, rows0 = forced_frame(0.0)
    Q0, V0 = exact(0.0), jax.jacfwd(exact)(0.0)
    A0, _ = consistent_acceleration(sys0, rows0, ddtop(0.0), Q0, V0, dt, beta)
    rope = jnp.arange(layout.size) < k * P
    is_u = rope & ((jnp.arange(layout.size) % P) < layout.nodes)
    scale_u = jnp.max(jnp.abs(jnp.where(is_u, Q0, 0.0))) + 1e-300
    scale_th = jnp.max(jnp.abs(jnp.where(rope & ~is_u, Q0, 0.0))) + 1e-300

    co = newmark_coefficients(beta, gamma)

    def advance(carry, i):
        Q, V, A = carry
        t1 = (i + 1) * dt
        system, rows = forced_frame(t1)
        new, _ = newmark_step(system, rows, Kinematics(Q, V, A, A), dt, co)  # the simulator's step
        err = jnp.abs(new.Q - exact(t1))
        return (new.Q, new.V, new.A), (jnp.max(jnp.where(is_u, err, 0.0)), jnp.max(jnp.where(rope & ~is_u, err, 0.0)))

    _, (eu, et) = jax.lax.scan(advance, (Q0, V0, A0), jnp.arange(steps))
    return MMSError(jnp.max(eu) / scale_u, jnp.max(et) / scale_th)


_manufactured_error = jax.jit(_manufactured_error_impl, static_argnames=("formulation", "n", "steps", "beta", "gamma"))


# --- discrete energy ---------------------------------------------------------------------------


def energy(system, Q, V):
    """Discrete energy V^T M V / 2 + Q^T K Q / 2 - F^T Q [J] of a frozen system (K symmetric)."""
    return 0.5 * V @ (system.M @ V) + 0.5 * Q @ (system.K @ Q) - system.F @ Q


def dissipation(system, V0, V1, dt):
    """Energy [J] the damping removes over one average-acceleration step: dt Vbar^T C Vbar."""
    Vbar = 0.5 * (V0 + V1)
    return dt * Vbar @ (system.C @ Vbar)


def trajectory(params, profile, deviation, config, n_steps: int):
    """Full states of ``n_steps`` simulator steps: Q, V, A each ``(n_steps + 1, D)``, and the
    system matrices at t = 0 (for a frozen profile, those of every step).

    Runs the simulator's own initial state and step (`jaxhoist.stepping`), for verification.
    """
    return _trajectory(params, profile, deviation, config, n_steps)


def _trajectory_impl(params, profile, deviation, config, n_steps):
    ctx, dev = prepare(params, profile, deviation, config)
    s0 = initial_state(params, profile, dev, config, ctx)

    def body(s, i):
        s1 = step(params, profile, dev, config, ctx, s, i)
        return s1, (s1.Q, s1.V, s1.A)

    _, (Q, V, A) = jax.lax.scan(body, s0, jnp.arange(n_steps, dtype=jnp.int64))
    cat = lambda x0, xs: jnp.concatenate([x0[None], xs])
    system = frame(params, profile, dev, config, ctx, 0.0, config.dt, +1).system
    return cat(s0.Q, Q), cat(s0.V, V), cat(s0.A, A), system


_trajectory = jax.jit(_trajectory_impl, static_argnames=("config", "n_steps"))
