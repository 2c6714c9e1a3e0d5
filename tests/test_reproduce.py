"""The paper's claims (docs/model.md, "The paper's claims") checked against the package's own Figures 5-8 runs."""

import json

import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import modal
from jaxhoist import reproduce as rp


@pytest.fixture(scope="module")
def cases():
    params, profile, devs, cfg, res = rp.paper_cases(progress=False)
    return params, profile, res, rp.summarize(res, rp.PAPER_XI, [])


@pytest.fixture(scope="module")
def track():
    params, profile = jh.HoistParams.paper(), jh.TrapezoidalProfile()
    return modal.track_modes(params, profile, np.linspace(0.0, 112.0, 113))


@pytest.mark.slow
def test_tightness_claims(cases):
    _, _, res, summ = cases
    s05, s10, s15 = summ
    # xi = 0.0005 keeps both ropes tight (margin: rope 2 stays above 20 kN).
    assert s05["slack_fraction"] == [0.0, 0.0] and min(s05["tension_bottom_min_N"]) > 20e3
    # xi = 0.001: rope 2 intermittently (nearly) slack: it touches zero, but only briefly (< 5% of the time).
    assert s10["tension_bottom_min_N"][1] < 5e3 and 0 < s10["slack_fraction"][1] < 0.05
    assert s10["slack_episodes"][1] >= 2
    # xi = 0.0015: rope 2 slackens and rope 1 peaks above 200 kN.
    assert s15["slack_fraction"][1] > 0.1 and s15["tension_bottom_max_N"][0] > 200e3
    assert s15["slack_fraction"][0] == 0.0


@pytest.mark.slow
def test_tension_difference_grows_with_xi(cases):
    diffs = [c["peak_tension_difference_N"] for c in cases[3]]
    assert diffs[0] < diffs[1] < diffs[2]


@pytest.mark.slow
def test_top_torques_rise_with_length_even_when_slack(cases):
    params, _, res, summ = cases
    # Start: the static T_c(0) Qc / Qa = 0.46 kN m of Figure 5(b) (1%: figure read to 2 digits).
    for c in summ:
        np.testing.assert_allclose(c["torque_top_start_Nm"], 460.0, rtol=0.01)
    # Both ropes' top torques rise from their minimum to the end of the descent; for the slack
    # rope of xi = 0.0015 by more than 5x (its own weight keeps twisting it).
    Mt = np.asarray(res.torque_top[2])
    t = np.asarray(res.t[2])
    for i in range(2):
        late = Mt[t > 20.0, i]
        assert late[-1] > 1.3 * late[: len(late) // 10].mean()
    assert Mt[-1, 1] > 5 * Mt[t > 15, 1].min()


@pytest.mark.slow
def test_frequency_claims(track):
    low = modal.lowest_by_kind(track)
    lon, tor, rot = low[:, 0], low[:, 1], low[:, 2]
    moving = (track.t > 1) & (track.t < 111)
    assert np.all(np.diff(lon[moving]) <= 1e-9) and np.all(np.diff(tor[moving]) <= 1e-9)
    assert lon[-1] < 0.2 * lon[0] and tor[-1] < 0.1 * tor[np.argmax(track.t >= 10)]
    # Conveyance rotation stays nearly constant: within 15% of its mean over the descent (it
    # veers with the 2nd longitudinal mode near 64 s), while longitudinal falls ~10x.
    ok = np.isfinite(rot)
    assert np.ptp(rot[ok]) < 0.15 * rot[ok].mean()
    v = np.asarray(jh.TrapezoidalProfile().kinematics(track.t)[1])
    exc = np.asarray(jh.DriveDeviation.paper().excitation_frequencies(v, 2.5))
    reson = modal.resonances(track, exc)
    in_window = [r for r in reson if 60.0 <= r["time_s"] <= 90.0]
    assert len(in_window) >= 2, reson


@pytest.mark.slow
def test_reproduce_cli_writes_everything(tmp_path):
    from jaxhoist.cli import REPRODUCE_FILES, main

    assert main(["reproduce", "--out", str(tmp_path), "--dt", "2e-3", "--quiet"]) == 0
    for name in REPRODUCE_FILES:
        assert (tmp_path / name).stat().st_size > 0, name
    d = np.load(tmp_path / "cases.npz")
    assert d["tension_bottom"].shape[0] == 3 and d["tension_bottom"].shape[2] == 2
    summ = json.loads((tmp_path / "summary.json").read_text())
    assert [c["xi"] for c in summ["cases"]] == list(rp.PAPER_XI)
    assert main(["reproduce", "--out", str(tmp_path), "--dt", "2e-3", "--quiet"]) == 2  # no silent overwrite


def test_slack_intervals_of_a_known_series():
    t = np.arange(10) * 0.5
    flags = np.array([1, 1, 0, 0, 1, 0, 1, 1, 1, 0], bool)
    assert rp.slack_intervals(t, flags) == [(0.0, 0.5), (2.0, 2.0), (3.0, 4.0)]
    assert rp.slack_intervals(t, np.zeros(10, bool)) == []
