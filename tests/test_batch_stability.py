"""Large batches run to completion, repeatedly: the regression test of the batched-LAPACK hang.

256 deviation designs and 64 parameter designs, each in one chunk, used to hang for good in 2
of 3 attempts (a batched LAPACK LU under vmap inside the time loop waiting for XLA's CPU
thread pool from inside that pool). The runs go in a subprocess with a timeout, so a hang
fails the test instead of blocking the suite; on one CPU device, and sharded over two (the
command line's default on 2 cores: every device runs its share, `jaxhoist.sweep_devices`).
"""

import json
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import json, time
    import jax, jax.numpy as jnp, numpy as np
    import jaxhoist as jh

    P, prof = jh.HoistParams.paper(), jh.TrapezoidalProfile()
    cfg = jh.SolverConfig(t_end=0.05, record_every=10)
    devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.linspace(0.0, 2e-3, 256))
    swept = jax.vmap(lambda s: P.replace(m_c=P.m_c * s, Qa=P.Qa * s))(jnp.linspace(0.8, 1.2, 64))
    out = {"devices": len(jh.sweep_devices() or [0])}
    for name, run in (("deviations", lambda: jh.sweep(P, prof, devs, cfg, chunk_size=256)),
                      ("parameters", lambda: jh.sweep(swept, prof, jh.DriveDeviation.paper(xi=1e-3), cfg,
                                                      chunk_size=64))):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            res = run()
            T = np.asarray(res.tension_bottom)
            times.append(time.perf_counter() - t0)
            assert np.isfinite(T).all() and (np.asarray(res.status) == 0).all()
        out[name] = {"shape": list(T.shape), "times": times}
    print(json.dumps(out))
""")


@pytest.mark.slow
@pytest.mark.parametrize("devices", [1, 2])
def test_large_batches_complete_repeatedly(devices, cpu_devices_env):
    # Generous: compilation of both programs takes ~1 min on a loaded 2-core machine; the runs
    # themselves are short (t_end = 0.05 s). A hang is the only way to use it up.
    # The suite's XLA flags: the hang was a batched LAPACK call in the loop waiting on XLA's
    # thread pool, a matter of the program, not of the fusion emitters.
    env = cpu_devices_env(devices)
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=900, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads(proc.stdout.strip().splitlines()[-1])
    assert rep["devices"] == devices
    assert rep["deviations"]["shape"] == [256, 6, 2]
    assert rep["parameters"]["shape"] == [64, 6, 2]
