"""jaxhoist: differentiable simulation of multi-rope hoists with time-varying rope length.

Importing jaxhoist enables JAX's float64 mode (``jax_enable_x64``), a process-wide JAX
setting: every computation in this package is float64.
"""
import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import design, metrics  # noqa: E402
from .deviation import DriveDeviation  # noqa: E402
from .frequencies import modes, natural_frequencies  # noqa: E402
from .motion import ConstantLength, TrapezoidalProfile  # noqa: E402
from .params import HoistParams  # noqa: E402
from .simulate import Result, SolverConfig, simulate  # noqa: E402
from .sweep import sweep  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ConstantLength",
    "DriveDeviation",
    "HoistParams",
    "Result",
    "SolverConfig",
    "TrapezoidalProfile",
    "modes",
    "natural_frequencies",
    "design",
    "metrics",
    "simulate",
    "sweep",
]
