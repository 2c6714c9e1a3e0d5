"""jaxhoist against an independent plain-NumPy implementation of the same model (benchmarks/)."""

import numpy as np

import jaxhoist as jh
from benchmarks.numpy_peer import Model


def test_numpy_peer_agrees_to_1e_8_on_5_s():
    t, T, T_top = Model(5).run(xi=5e-4, kappa_s=1e-3, t_end=5.0, record_every=10)
    r = jh.simulate(
        jh.HoistParams.paper(),
        jh.TrapezoidalProfile(),
        jh.DriveDeviation.paper(xi=5e-4),
        jh.SolverConfig(t_end=5.0, record_every=10, slack="off"),
    )
    np.testing.assert_allclose(np.asarray(r.t), t, rtol=0, atol=1e-12)
    assert np.abs(np.asarray(r.tension_bottom) - T).max() <= 1e-8 * np.abs(T).max()
    assert np.abs(np.asarray(r.tension_top) - T_top).max() <= 1e-8 * np.abs(T_top).max()
