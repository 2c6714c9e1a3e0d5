import sys
from pathlib import Path

import jaxhoist  # noqa: F401  (enables float64 before any test imports jax.numpy)

# The benchmark peers (an independent NumPy implementation) live at the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


import os

import jax
import pytest

# Many tests compile the same programs (default configurations) in different modules and in
# both xdist workers: a persistent compilation cache shared by the session's processes (and the
# notebook kernels, through the environment) turns the repeats into disk reads. Test-only.
_CACHE = Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax_compilation"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE))
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@pytest.fixture(autouse=True, scope="module")
def _fresh_jax_caches():
    """Free compiled executables after each test module: a long session otherwise accumulates
    hundreds of them (one XLA compile segfaulted late in a single-process run)."""
    yield
    jax.clear_caches()


@pytest.fixture(scope="session")
def paper_params():
    """The paper's Table 1 hoist (2 ropes)."""
    import jaxhoist as jh

    return jh.HoistParams.paper()


@pytest.fixture(scope="session")
def paper_profile():
    """The paper's trapezoidal descent, 30 m -> 1566 m at 16 m/s and 1 m/s^2 (112 s)."""
    import jaxhoist as jh

    return jh.TrapezoidalProfile()
