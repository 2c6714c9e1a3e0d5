"""The step's time-dependent inputs (`jaxhoist.frames`): the forms of the load."""

import jax
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import driver, frames

# A short triangular travel whose jumps of a(t) (0.5505 s, 1.101 s) fall inside steps of
# 1 ms: the split steps and the restarts form their loads from single frames (`frames.frame`).
PROFILE = jh.TrapezoidalProfile(l0=30.0, l_max=31.0, v_max=16.0, a_max=3.3)
CFG = jh.SolverConfig(t_end=1.2, record_every=10, slack="hard")


def _ctx(batch_axis=None, shared=False):
    return frames.Context(None, None, None, None, batch_axis, shared)  # type: ignore[arg-type]


def test_load_form_by_run():
    short, long = jh.SolverConfig(n_elements=frames.DENSE_ROPE_MAX), jh.SolverConfig(n_elements=9)
    assert frames.load_form(short, _ctx()) == "stacked"
    assert frames.load_form(short, _ctx("designs", shared=True)) == "dense"
    assert frames.load_form(short, _ctx("designs", shared=False)) == "blocks"
    for ctx in (_ctx(), _ctx("designs", True), _ctx("designs", False)):
        assert frames.load_form(long, ctx) == "blocks"  # the O(n^2) forms only for short ropes


@pytest.mark.parametrize("form", ["blocks", "dense"])
def test_load_forms_give_one_run(paper_params, monkeypatch, form):
    # One run with its stacked element blocks (the default) and with each other form.
    dev = jh.DriveDeviation.paper(xi=1e-3)
    n = driver.n_records(PROFILE, CFG)

    def run():
        return jax.jit(lambda: driver.run_impl(paper_params, PROFILE, dev, CFG, n, split=True))()

    ref = run()
    with monkeypatch.context() as m:
        m.setattr(frames, "load_form", lambda cfg, ctx: form)
        other = run()
    for name in ("tension_bottom", "tension_top", "conveyance_disp"):
        a, b = np.asarray(getattr(ref, name)), np.asarray(getattr(other, name))
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * np.abs(a).max(), err_msg=name)
    assert np.ptp(np.asarray(ref.tension_bottom)) > 1e3  # a response worth comparing
