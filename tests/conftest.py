import sys
from pathlib import Path

import jaxhoist  # noqa: F401  (enables float64 before any test imports jax.numpy)

# The benchmark peers (an independent NumPy implementation) live at the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _fresh_jax_caches():
    """Free compiled executables after each test module: a long session otherwise accumulates
    hundreds of them (one XLA compile segfaulted late in a single-process run)."""
    yield
    jax.clear_caches()
