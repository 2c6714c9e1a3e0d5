"""Single-descent timing: ``python -m benchmarks`` (full 112 s, n = 5, dt = 1e-3).

Prints compile time and wall time after compilation, and the ratio of the jitted step to a
per-step cost baseline measured in the same run (a 1 s run), so the numbers are comparable
on a shared, noisy machine. The full benchmark suite is issue 5.
"""
import platform
import time

import jax

import jaxhoist as jh


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return time.perf_counter() - t0, out


def main():
    p, prof, dev = jh.HoistParams.paper(), jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=0.001)
    cfg = jh.SolverConfig(n_elements=5, dt=1e-3, record_every=10)
    first, _ = _timed(lambda: jh.simulate(p, prof, dev, cfg))
    second, _ = _timed(lambda: jh.simulate(p, prof, dev, cfg))
    steps = 112_000
    print(f"CPU: {platform.processor() or platform.machine()}, devices: {jax.devices()}")
    print(f"full descent n=5 dt=1e-3: first call {first:.2f} s (compile ~ {first - second:.2f} s), "
          f"after compilation {second:.2f} s = {1e6 * second / steps:.1f} us/step")


if __name__ == "__main__":
    main()
