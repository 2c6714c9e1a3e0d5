"""Static solver choices: `SolverConfig`, its validation and the integrator constants."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .elements import FORMULATIONS
from .newmark import Coefficients, alpha_coefficients, newmark_coefficients

SLACK_MODES = ("hard", "smooth", "off")
INITIAL_STATES = ("static", "zero")
INTEGRATORS = ("newmark", "generalized_alpha")
RECORD_MODES = ("point", "mean")
CHECKPOINTS = ("auto", "records", "segments")


def is_int(x) -> bool:
    """True for a Python or NumPy integer (not a bool)."""
    return bool(isinstance(x, (int, np.integer)) and not isinstance(x, bool))


def is_positive(x) -> bool:
    """True for a finite real number > 0 (not a bool)."""
    return bool(
        isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool) and math.isfinite(x) and x > 0
    )


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static solver choices (hashable; changing one recompiles).

    Attributes:
        n_elements: Elements per rope (n >= 1).
        dt: Time step [s].
        t_end: Simulated time [s]; None: the profile's ``duration``.
        record_every: Steps between recorded samples.
        slack: "hard" (0/1 switching with a plastic re-tightening impact), "smooth" (a smooth
            tension-only contact law, for gradients) or "off" (always tight).
        temperature: Width of the smooth contact [-]: delta = temperature x (static stretch of
            one element) = temperature (m_c g / k) (l / n) / Qa; the contact force is
            (m_c g / k) exp(-gap / delta). Smaller is closer to "hard" (and stiffer).
        contact_iterations: Newton iterations per step on the smooth contact law.
        beta, gamma: Newmark parameters (default average acceleration 1/4, 1/2); used by
            integrator "newmark" only.
        initial: "static" (static equilibrium at t = 0) or "zero" (the paper's literal Q = 0).
        formulation: "paper" (the Appendix matrices verbatim, docs/model.md) or "consistent"
            (Galerkin weak form with Kelvin-Voigt damping on the material strain rate,
            docs/formulation.md). Conveyance, constraints, slack and time stepping are shared.
        integrator: "newmark" (Newmark-beta with beta, gamma; the default) or
            "generalized_alpha" (Chung-Hulbert 1993, second order, high-frequency dissipation
            set by rho_inf; its own beta and gamma override the fields; see
            `jaxhoist.newmark`). Both use the matrices at t_{n+1} and enforce the
            constraints exactly at t_{n+1}.
        rho_inf: Spectral radius at infinity of "generalized_alpha", in [0, 1]: 1 is
            average-acceleration Newmark (reproduced to round-off), smaller damps the
            unresolved high-frequency modes more (0: annihilated in one step).
        record: "point" (each sample is the state at that step) or "mean" (each sample after
            t = 0 is the mean over the ``record_every`` steps of the interval ending at its
            time: a box filter against aliasing; t stays the interval's end, slack = any step
            slack, valid = all steps valid, constraint_residual = the interval's maximum).
        checkpoint: What reverse mode (`jax.grad`) stores of the forward run; forward runs
            and forward mode (`jax.jvp`, `jax.jacfwd`) compute the same values with each
            (to round-off; each is its own compiled program). "records": the state at
            every record (``(records, state)``: 1.6 kB per record at n = 5), each record
            recomputed once on the way back; "segments": nested segments of ~sqrt(records)
            records, ~2 sqrt(records) states for any record count, each record recomputed
            twice (about one forward run more); "auto" (the default): "records" when one
            design's states take at most `jaxhoist.checkpoints.RECORD_CHECKPOINT_BYTES` and the run
            is neither one design of a `jaxhoist.sweep` nor chunked, "segments" otherwise.
            Under your own ``vmap`` of ``jax.grad``, "records" stores that much per design:
            choose "segments" for large batches.
    """

    n_elements: int = 5
    dt: float = 1e-3
    t_end: float | None = None
    record_every: int = 10
    slack: str = "hard"
    temperature: float = 0.01
    contact_iterations: int = 4
    beta: float = 0.25
    gamma: float = 0.5
    initial: str = "static"
    formulation: str = "paper"
    integrator: str = "newmark"
    rho_inf: float = 1.0
    record: str = "point"
    checkpoint: str = "auto"

    def __post_init__(self) -> None:
        def bad(name: str, rule: str):
            raise ValueError(f"SolverConfig.{name} = {getattr(self, name)!r} is invalid; it must be {rule}")

        def real(x) -> bool:
            return isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool)

        if not is_int(self.n_elements) or self.n_elements < 1:
            bad("n_elements", "an integer >= 1")
        if not is_positive(self.dt):
            bad("dt", "a finite number > 0 [s]")
        if self.t_end is not None and not is_positive(self.t_end):
            bad("t_end", "None or a finite number > 0 [s]")
        if not is_int(self.record_every) or self.record_every < 1:
            bad("record_every", "an integer >= 1")
        if self.slack not in SLACK_MODES:
            bad("slack", f"one of {SLACK_MODES}")
        if not is_positive(self.temperature):
            bad("temperature", "a finite number > 0")
        if not is_int(self.contact_iterations) or self.contact_iterations < 1:
            bad("contact_iterations", "an integer >= 1")
        if not (real(self.beta) and 0 < self.beta <= 0.5):
            bad("beta", "in (0, 0.5]")
        if not (real(self.gamma) and 0 < self.gamma <= 1.0):
            bad("gamma", "in (0, 1]")
        if self.initial not in INITIAL_STATES:
            bad("initial", f"one of {INITIAL_STATES}")
        if self.formulation not in FORMULATIONS:
            bad("formulation", f"one of {FORMULATIONS}")
        if self.integrator not in INTEGRATORS:
            bad("integrator", f"one of {INTEGRATORS}")
        if not (real(self.rho_inf) and 0.0 <= self.rho_inf <= 1.0):
            bad("rho_inf", "a number in [0, 1]")
        if self.record not in RECORD_MODES:
            bad("record", f"one of {RECORD_MODES}")
        if self.checkpoint not in CHECKPOINTS:
            bad("checkpoint", f"one of {CHECKPOINTS}")

    def replace(self, **changes) -> SolverConfig:
        """A copy with ``changes`` applied (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain-Python dictionary of the fields (JSON metadata, case files)."""
        return dataclasses.asdict(self)


def coefficients(cfg: SolverConfig) -> Coefficients:
    """The integrator constants of ``cfg`` (alpha_m, alpha_f, beta, gamma; beta_eff, gamma_eff)."""
    if cfg.integrator == "generalized_alpha":
        return alpha_coefficients(cfg.rho_inf)
    return newmark_coefficients(cfg.beta, cfg.gamma)
