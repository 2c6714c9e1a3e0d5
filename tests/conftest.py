import sys
from pathlib import Path

import jaxhoist  # noqa: F401  (enables float64 before any test imports jax.numpy)

# The benchmark peers (an independent NumPy implementation) live at the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
