import sys
from pathlib import Path

import jaxhoist  # noqa: F401  (enables float64 before any test imports jax.numpy)

# The benchmark peers (an independent NumPy implementation) live at the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


import os

# XLA's older CPU fusion emitters compile this project's programs in 55-70 % of the time (one
# descent: 5-6 s against 8-9 s) but run the time stepping up to 1.3x slower (one descent and a
# 64-design parameter sweep, side by side in one process; jaxhoist.compilation): the library
# takes them only for programs that compile longer than they run, the compile-bound test
# suite for every program (a full run: 3070 against 3560 CPU-seconds, measured on 2 cores). Results agree to round-off (a descent
# through slack episodes: 1.2e-6 N, 6e-12 relative). Set before JAX's first operation (the
# flags are read when the CPU backend starts); notebook kernels and CLI subprocesses inherit
# them.
# Each flag once (dict.fromkeys): xdist workers inherit the flag from the controller, and a
# flag given twice would be another compilation-cache key than the same flag once.
os.environ["XLA_FLAGS"] = " ".join(
    dict.fromkeys((os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").split())
)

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


@pytest.fixture(scope="session")
def cpu_devices_env():
    """``env(devices)``: the environment of a subprocess that runs JAX on ``devices`` CPU devices,
    with the suite's XLA flags (its faster-compiling fusion emitters) less any device count."""

    def env(devices: int) -> dict:
        flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f]
        return dict(os.environ, XLA_FLAGS=" ".join(flags), JAX_PLATFORMS="cpu", JAX_NUM_CPU_DEVICES=str(devices))

    return env
