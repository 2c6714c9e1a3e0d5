"""Slack ropes over the full 112 s descent (hard switching with the plastic impact law)."""

import numpy as np
import pytest

import jaxhoist as jh


def _episodes(flags):
    """(start index, length) of every run of True in a 1-d bool array."""
    d = np.diff(np.concatenate([[0], flags.astype(int), [0]]))
    starts, ends = np.where(d == 1)[0], np.where(d == -1)[0]
    return starts, ends - starts


@pytest.fixture(scope="module")
def slack_run(paper_params):
    cfg = jh.SolverConfig(record_every=1, slack="hard")
    return jh.simulate(paper_params, jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=0.0015), cfg)


@pytest.mark.slow
def test_rope2_goes_slack_and_retightens_without_chatter(slack_run):
    r = slack_run
    slack = np.asarray(r.slack)
    assert not slack[:, 0].any()  # rope 1 carries the load throughout
    starts, lengths = _episodes(slack[:, 1])
    assert len(starts) >= 2  # it goes slack, re-tightens, goes slack again
    tight_starts, tight_lengths = _episodes(~slack[:, 1])
    # No chatter: every slack or tight spell lasts several steps, and there are few of them.
    assert lengths.min() >= 3 and tight_lengths.min() >= 3
    assert len(starts) < 50
    assert np.isfinite(np.asarray(r.tension_bottom)).all()
    assert np.abs(np.asarray(r.tension_bottom)).max() < 5e5  # no blow-up (N)
    # While slack the free end reads ~0: eq. (6) leaves a few kN (docs/model.md, "Outputs").
    T2 = np.asarray(r.tension_bottom)[:, 1]
    assert np.abs(T2[slack[:, 1]]).max() < 5e3
    # Tight ropes keep their constraints exactly; rope 1 peaks above 200 kN (paper, Fig. 7).
    assert np.asarray(r.constraint_residual).max() < 1e-10
    assert np.asarray(r.tension_bottom)[:, 0].max() > 200e3


@pytest.mark.slow
def test_slack_off_never_slackens(paper_params):
    cfg = jh.SolverConfig(record_every=100, slack="off")
    r = jh.simulate(paper_params, jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=0.0015), cfg)
    assert not np.asarray(r.slack).any()
    assert np.asarray(r.tension_bottom)[:, 1].min() < 0  # compression is what slack prevents
