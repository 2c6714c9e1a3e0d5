"""The step's time-dependent inputs (`jaxhoist.frames`): the forms of the load."""

import jax
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import driver, frames
from jaxhoist.assembly import Layout, assemble
from jaxhoist.kkt import DENSE_ROPE_MAX
from jaxhoist.newmark import dynamic_load

# A short triangular travel whose jumps of a(t) (0.5505 s, 1.101 s) fall inside steps of
# 1 ms: the split steps and the restarts form their loads from single frames (`frames.frame`).
PROFILE = jh.TrapezoidalProfile(l0=30.0, l_max=31.0, v_max=16.0, a_max=3.3)
CFG = jh.SolverConfig(t_end=1.2, record_every=10, slack="hard")
DEV = jh.DriveDeviation.paper(xi=1e-3)


def _ctx(batch_axis=None, shared=False):
    return frames.Context(None, None, None, None, batch_axis, shared)  # type: ignore[arg-type]


def test_load_form_by_run():
    short, long = jh.SolverConfig(n_elements=DENSE_ROPE_MAX), jh.SolverConfig(n_elements=DENSE_ROPE_MAX + 1)
    assert frames.load_form(short, _ctx()) == "stacked"
    assert frames.load_form(short, _ctx("designs", shared=True)) == "dense"
    assert frames.load_form(short, _ctx("designs", shared=False)) == "blocks"
    for ctx in (_ctx(), _ctx("designs", True), _ctx("designs", False)):
        assert frames.load_form(long, ctx) == "blocks"  # the O(n^2) forms only for short ropes
    s = assemble(jh.HoistParams.paper(), 700.0, 8.0, 0.3, 2)
    with pytest.raises(ValueError, match="'stacke' is not one of"):
        frames.load_blocks(s, "stacke")


@pytest.mark.parametrize("equaliser", [None, jh.Equaliser(stroke=0.5)])
@pytest.mark.parametrize("n", [1, 5, 9])
def test_every_load_form_gives_the_element_load(equaliser, n):
    # The rope part and the small DOFs' part (3 x 3, or 5 x 5 with the equaliser's pistons).
    p = jh.HoistParams.paper(equaliser=equaliser)
    s = assemble(p, 700.0, 8.0, 0.3, n)
    size = Layout(2, n, 0 if equaliser is None else 2).size
    V, Q = np.random.default_rng(n).normal(size=(2, size))
    ref = np.asarray(dynamic_load(s, V, Q))
    for form in ("stacked", "dense"):
        got = np.asarray(dynamic_load(s, V, Q, frames.load_blocks(s, form)))
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max(), err_msg=form)


@pytest.fixture(scope="module")
def stacked_run(paper_params):
    """The run with its own load form (stacked element blocks), compiled afresh."""
    n = driver.n_records(PROFILE, CFG)
    return jax.jit(lambda: driver.run_impl(paper_params, PROFILE, DEV, CFG, n, split=True))()


@pytest.mark.parametrize("form", ["blocks", "dense"])
def test_load_forms_give_one_run(paper_params, stacked_run, monkeypatch, form):
    # The same run with each other form of the load (`load_form` read while tracing).
    n = driver.n_records(PROFILE, CFG)
    monkeypatch.setattr(frames, "load_form", lambda cfg, ctx: form)
    other = jax.jit(lambda: driver.run_impl(paper_params, PROFILE, DEV, CFG, n, split=True))()
    for name in ("tension_bottom", "tension_top", "conveyance_disp"):
        a, b = np.asarray(getattr(stacked_run, name)), np.asarray(getattr(other, name))
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * np.abs(a).max(), err_msg=name)
    assert np.ptp(np.asarray(stacked_run.tension_bottom)) > 1e3  # a response worth comparing
