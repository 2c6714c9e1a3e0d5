"""The jaxhoist command line: documented files, one-line errors with exit code 2."""
import json
import subprocess
import sys

import numpy as np
import pytest

from jaxhoist.cli import RESULT_KEYS, main


def test_simulate_writes_documented_file(tmp_path, capsys):
    out = tmp_path / "run.npz"
    rc = main(["simulate", "--t-end", "2", "--record-dt", "0.05", "--out", str(out), "--quiet"])
    assert rc == 0
    d = np.load(out)
    for k in RESULT_KEYS:
        assert k in d.files, k
    steps = 2 / 0.05 + 1
    assert d["t"].shape == (steps,) and d["tension_bottom"].shape == (steps, 2)
    assert d["conveyance_acc"].shape == (steps, 3) and d["slack"].dtype == bool
    meta = json.loads(str(d["meta"]))
    assert meta["case"]["deviation"]["xi"] == [0.0, 0.001] and meta["case"]["solver"]["dt"] == 1e-3
    # e_2(t) = kappa_s R sin(2 (l - l0) / R) + xi (l - l0): check the last sample independently.
    s = d["length"][-1] - 30.0
    np.testing.assert_allclose(d["deviation"][-1, 1], 2.5e-3 * np.sin(2 * s / 2.5) + 1e-3 * s, rtol=1e-12)
    # Never overwrite by surprise.
    assert main(["simulate", "--t-end", "2", "--out", str(out), "--quiet"]) == 2
    assert "exists" in capsys.readouterr().err


def test_frequencies_file(tmp_path):
    out = tmp_path / "f.npz"
    assert main(["frequencies", "--lengths", "30,500", "--count", "4", "--out", str(out)]) == 0
    d = np.load(out)
    assert d["freq_hz"].shape == (2, 4) and np.all(np.diff(d["freq_hz"], axis=1) >= 0)


@pytest.mark.parametrize("argv,word", [
    (["simulate", "--xi", "abc", "--out", "x.npz"], "--xi"),
    (["simulate", "--n-elements", "0", "--out", "x.npz"], "n_elements"),
    (["simulate", "--dt", "-1", "--out", "x.npz"], "dt"),
    (["simulate", "--v-max", "0", "--out", "x.npz"], "v_max"),
    (["simulate", "--record-dt", "0.0015", "--out", "x.npz"], "record-dt"),
    (["simulate", "--slack", "maybe", "--out", "x.npz"], "--slack"),
    (["simulate"], "--out"),
    (["frequencies", "--lengths", "30,-5", "--out", "f.npz"], "lengths"),
    (["bogus"], "bogus"),
])
def test_bad_arguments_exit_2_with_one_line(argv, word, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "jaxhoist.cli", *argv], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], proc.stderr
    assert not (tmp_path / "x.npz").exists()



def test_simulate_timing_and_integrator_options(tmp_path, capsys, monkeypatch):
    import jaxhoist.timing as timing
    seen = []

    def spy(*args, **kwargs):
        seen.append(original(*args, **kwargs))
        return seen[-1]

    original = timing.time_step_and_run
    monkeypatch.setattr(timing, "time_step_and_run", spy)
    out = tmp_path / "p.npz"
    argv = ["simulate", "--t-end", "0.2", "--n-elements", "2", "--integrator", "generalized_alpha",
            "--rho-inf", "0.7", "--record", "mean", "--record-dt", "0.02", "--timing", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for word in ("assembly.assemble", "kkt.solve_kkt", "stepping.step", "stepping.sample", "steps/s", "compile"):
        assert word in text, text
    prof, res = seen[0]
    us = prof["us_per_call"]
    assert set(us) == {"assemble", "solve_kkt", "step", "record", "rest"}
    assert all(us[k] > 0 for k in ("assemble", "solve_kkt", "step", "record")) and us["solve_kkt"] < us["step"]
    assert prof["fraction_of_step"]["step"] == 1.0 and prof["n_steps"] == 200 and prof["compile_s"] > 0
    d = np.load(out)
    solver = json.loads(str(d["meta"]))["case"]["solver"]
    assert (solver["integrator"], solver["rho_inf"], solver["record"]) == ("generalized_alpha", 0.7, "mean")
    assert d["t"].shape == (11,)
    np.testing.assert_array_equal(d["tension_bottom"], np.asarray(res.tension_bottom))  # the profiled run
    # --rho-inf needs the generalized-alpha integrator.
    assert main(["simulate", "--rho-inf", "0.5", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--rho-inf" in capsys.readouterr().err
