"""jaxhoist: differentiable simulation of multi-rope hoists with time-varying rope length.

Importing jaxhoist enables JAX's float64 mode (``jax_enable_x64``), a process-wide JAX
setting and the package's only global state: every computation in this package is float64.
The one other process-wide JAX setting jaxhoist touches is the persistent compilation cache,
and only when you call `jaxhoist.compilation.use_cache` (or pass ``--cache-dir``).

Module layout: each module holds one concept and is named for it (``contact`` the slack law,
``stepping`` one time step, ``driver`` the scanned loop, ``recording`` the outputs, ...).
Names starting with an underscore are private to their module; what modules share is an
internal API with plain names. The public API is re-exported here.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import compilation, design, equaliser, metrics, stroke_design  # noqa: E402
from .batch import compile_ahead, sweep  # noqa: E402
from .deviation import DriveDeviation  # noqa: E402
from .driver import simulate  # noqa: E402
from .emergency import EmergencyStop  # noqa: E402
from .equaliser import Equaliser  # noqa: E402
from .modal import modes, natural_frequencies, track_modes  # noqa: E402
from .motion import ConstantLength, TrapezoidalProfile, profile_from_dict  # noqa: E402
from .params import HoistParams  # noqa: E402
from .placement import sweep_devices  # noqa: E402
from .profiles_scurve import SCurveProfile  # noqa: E402
from .profiles_tabulated import TabulatedProfile  # noqa: E402
from .result import Result  # noqa: E402
from .solver import SolverConfig  # noqa: E402

try:
    __version__ = _version("jaxhoist")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = [
    "ConstantLength",
    "DriveDeviation",
    "EmergencyStop",
    "Equaliser",
    "HoistParams",
    "Result",
    "SCurveProfile",
    "SolverConfig",
    "TabulatedProfile",
    "TrapezoidalProfile",
    "__version__",
    "compilation",
    "compile_ahead",
    "design",
    "equaliser",
    "metrics",
    "modes",
    "natural_frequencies",
    "profile_from_dict",
    "simulate",
    "stroke_design",
    "sweep",
    "sweep_devices",
    "track_modes",
]
