"""The jaxhoist command line: documented files, one-line errors with exit code 2."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxhoist.cli import RESULT_KEYS, main


def test_simulate_writes_documented_file(tmp_path, capsys):
    out = tmp_path / "run.npz"
    # The short run every fast test shares (n = 2, 0.2 s, 10 ms records): compiled once, then cached.
    rc = main(["simulate", "--t-end", "0.2", "--n-elements", "2", "--record-dt", "0.01", "--out", str(out), "--quiet"])
    assert rc == 0
    d = np.load(out)
    for k in RESULT_KEYS:
        assert k in d.files, k
    steps = 0.2 / 0.01 + 1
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


@pytest.mark.parametrize("command", ["simulate", "sweep", "tolerance", "reproduce", "report"])
def test_a_cache_dir_that_is_a_file_exits_2_and_keeps_the_file(command, tmp_path, capsys):
    taken = tmp_path / "taken"
    taken.write_text("mine")
    out = tmp_path / "out.npz"
    rc = main([command, "--cache-dir", str(taken), "--out", str(out), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a directory" in err[0] and "taken" in err[0]
    assert taken.read_text() == "mine" and not out.exists()


def test_frequencies_file(tmp_path):
    out = tmp_path / "f.npz"
    assert main(["frequencies", "--lengths", "30,500", "--count", "4", "--out", str(out)]) == 0
    d = np.load(out)
    assert d["freq_hz"].shape == (2, 4) and np.all(np.diff(d["freq_hz"], axis=1) >= 0)


@pytest.mark.parametrize(
    "argv,word",
    [
        (["simulate", "--xi", "abc", "--out", "x.npz"], "--xi"),
        (["simulate", "--n-elements", "0", "--out", "x.npz"], "n_elements"),
        (["simulate", "--dt", "-1", "--out", "x.npz"], "dt"),
        (["simulate", "--v-max", "0", "--out", "x.npz"], "v_max"),
        (["simulate", "--record-dt", "0.0015", "--out", "x.npz"], "record-dt"),
        (["simulate", "--slack", "maybe", "--out", "x.npz"], "--slack"),
        (["simulate"], "--out"),
        (["frequencies", "--lengths", "30,-5", "--out", "f.npz"], "lengths"),
        (["bogus"], "bogus"),
        (["sweep", "--xi", "0:0.001:3", "--cores", "0", "--out", "x.npz"], "--cores"),
        (["tolerance", "--cores", "100000", "--out", "x.npz"], "--cores"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, word, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "jaxhoist.cli", *argv], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], proc.stderr
    assert not (tmp_path / "x.npz").exists()


def test_sweeping_commands_take_one_cpu_device_per_core():
    # Importing the command line runs no JAX operation, so it can still set the CPU device
    # count: every usable core by default, the environment's own choice kept.
    code = (
        "import jax; from jaxhoist.cli.app import use_cores, usable_cores; use_cores(None); "
        "import jaxhoist as jh; print(len(jax.devices()), usable_cores(), len(jh.sweep_devices() or [0]))"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    devices, cores, sharded = map(int, out.stdout.split())
    assert devices == cores == sharded
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=dict(env, JAX_NUM_CPU_DEVICES="1"), check=True
    )
    assert out.stdout.split()[0] == "1"


@pytest.mark.slow
def test_simulate_timing_and_integrator_options(tmp_path, capsys, monkeypatch):
    import jaxhoist.timing as timing

    seen = []

    def spy(*args, **kwargs):
        seen.append(original(*args, **kwargs))
        return seen[-1]

    original = timing.time_step_and_run
    monkeypatch.setattr(timing, "time_step_and_run", spy)
    out = tmp_path / "p.npz"
    argv = [
        "simulate",
        "--t-end",
        "0.2",
        "--n-elements",
        "2",
        "--integrator",
        "generalized_alpha",
        "--rho-inf",
        "0.7",
        "--record",
        "mean",
        "--record-dt",
        "0.02",
        "--timing",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    for word in (
        "frames.plan",
        "kkt.factor",
        "kkt.solve_factored",
        "stepping.sample",
        "steps/s",
        "compile",
        "GFLOP/s",
    ):
        assert word in text, text
    prof, res = seen[0]
    us = prof["us_per_call"]
    assert set(us) == {"assemble", "factor", "solve_kkt", "step", "record", "rest"}
    assert (
        all(us[k] > 0 for k in ("assemble", "factor", "solve_kkt", "step", "record")) and us["solve_kkt"] < us["step"]
    )
    # XLA's flop count: the factorisation and the solve are parts of the step.
    assert 0 < prof["kflop"]["solve_kkt"] < prof["kflop"]["step"] and prof["kflop"]["factor"] > 0
    assert prof["fraction_of_step"]["step"] == 1.0 and prof["n_steps"] == 200 and prof["compile_s"] > 0
    d = np.load(out)
    solver = json.loads(str(d["meta"]))["case"]["solver"]
    assert (solver["integrator"], solver["rho_inf"], solver["record"]) == ("generalized_alpha", 0.7, "mean")
    assert d["t"].shape == (11,)
    np.testing.assert_array_equal(d["tension_bottom"], np.asarray(res.tension_bottom))  # the profiled run
    # --rho-inf needs the generalized-alpha integrator.
    assert main(["simulate", "--rho-inf", "0.5", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--rho-inf" in capsys.readouterr().err


# --- the case file and the profile options reach sweep, tolerance and frequencies --------------------------------
CASE_TOML = """
[params]
m_c = 18000.0
[profile]
kind = "emergency-stop"
t_trip = 8.0
deceleration = 3.0
[profile.base]
kind = "trapezoidal"
l0 = 50.0
l_max = 800.0
v_max = 10.0
a_max = 0.5
[solver]
n_elements = 3
"""


def fake_batch(params, profile, devs, cfg, chunk_size=32, progress=False, **kwargs):
    """A batched Result of designs at rest (imbalance 0), the last one flagged as diverged; records the call."""
    import jax.numpy as jnp

    from jaxhoist.driver import n_records
    from jaxhoist.result import Result

    fake_batch.calls.append((params, profile, devs, cfg))
    B, k = np.asarray(devs.xi).shape
    n = n_records(profile, cfg) + 1
    t = np.broadcast_to(np.arange(n) * cfg.dt * cfg.record_every, (B, n))
    z = np.zeros((B, n, k))
    valid = np.ones((B, n), bool)
    valid[-1, -1] = False
    return Result(
        t=jnp.asarray(t),
        length=jnp.asarray(profile.kinematics(jnp.asarray(t))[0]),
        tension_bottom=jnp.asarray(z + 1e5),
        tension_top=z,
        torque_top=z,
        torque_bottom=z,
        conveyance_disp=np.zeros((B, n, 3)),
        conveyance_acc=np.zeros((B, n, 3)),
        slack=z > 0,
        mask=z + 1,
        deviation=z,
        constraint_residual=z[..., 0],
        valid=jnp.asarray(valid),
    )


def test_sweep_takes_the_case_file_and_profile_options(tmp_path, capsys, monkeypatch):
    import jaxhoist as jh

    fake_batch.calls = []
    monkeypatch.setattr(jh, "sweep", fake_batch)
    (tmp_path / "case.toml").write_text(CASE_TOML)
    out, plot = tmp_path / "s.npz", tmp_path / "s.png"
    argv = [
        "sweep",
        "--config",
        str(tmp_path / "case.toml"),
        "--xi",
        "0:2e-3:3",
        "--kappa-s",
        "0:1e-3:2",
        "--j-max",
        "0.4",
        "--brake-delay",
        "0.5",
        "--t-end",
        "6",
        "--out",
        str(out),
        "--plot",
        str(plot),
    ]
    assert main(argv) == 3  # the fake's last design diverged: written, reported, exit 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 of 6 designs diverged" in err[0] and "nothing written" not in err[0], err
    params, profile, devs, cfg = fake_batch.calls[0]
    assert float(params.m_c) == 18000.0 and cfg.n_elements == 3 and cfg.t_end == 6.0 and cfg.record_every == 10
    assert (
        profile.to_dict()
        == jh.EmergencyStop(
            jh.SCurveProfile(l0=50.0, l_max=800.0, v_max=10.0, a_max=0.5, j_max=0.4),
            t_trip=8.0,
            deceleration=3.0,
            delay=0.5,
        ).to_dict()
    )
    np.testing.assert_allclose(np.asarray(devs.xi)[:, 1], np.repeat([0.0, 1e-3, 2e-3], 2))
    np.testing.assert_allclose(np.asarray(devs.kappa_s), np.tile([[0.0, 0.0], [1e-3, 1e-3]], (3, 1)))
    d = np.load(out)
    assert d["status"].tolist() == [0, 0, 0, 0, 0, 1] and tuple(d["grid_shape"]) == (3, 2)
    meta = json.loads(str(d["meta"]))
    assert meta["case"]["profile"] == profile.to_dict() and "exits 3" in meta["metrics"]["status"]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tolerance_takes_the_case_file(tmp_path, capsys, monkeypatch):
    from jaxhoist import design

    seen = {}

    def fake_basis(params, profile, config, progress=False, chunk=None):
        seen["basis"], seen["chunk"] = object(), chunk
        return seen["basis"]

    def fake_xi(limit, kappa_s, params, profile, config, basis=None):
        seen["xi"] = (params, profile, config, basis)
        return design.XiTolerance(1e-3, True, 0.01, 3, [(0.0, 0.01)], "fake: xi <= 0.001")

    def fake_alloc(limit, **kw):
        seen["alloc"] = kw
        return design.ToleranceAllocation(1e-3, 2e-3, 3.0, 0.09, limit, 0.095, 0.092, 1e-4, [(0, 3.0, 0.09)])

    monkeypatch.setattr(design, "basis_responses", fake_basis)
    monkeypatch.setattr(design, "max_tolerable_xi", fake_xi)
    monkeypatch.setattr(design, "allocate_tolerances", fake_alloc)
    (tmp_path / "case.toml").write_text(CASE_TOML)
    out = tmp_path / "t.json"
    argv = ["tolerance", "--config", str(tmp_path / "case.toml"), "--samples", "20", "--verify", "2", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    params, profile, cfg, basis = seen["xi"]
    assert basis is seen["basis"] and seen["alloc"]["basis"] is basis  # one set of basis runs for both
    assert float(params.m_c) == 18000.0 and profile.to_dict()["kind"] == "emergency-stop"
    assert cfg.slack == "off" and cfg.n_elements == 3 and seen["alloc"]["profile"] is profile
    assert seen["alloc"]["samples"] == 20 and seen["alloc"]["verify"] == 2
    assert seen["chunk"] == 2  # the basis runs in the program of the verification's 2 drums
    written = json.loads(out.read_text())
    assert written["case"]["profile"] == profile.to_dict() and written["allocation"]["t_xi"] == 1e-3


def test_help_documents_the_exit_codes_and_the_status(capsys):
    for command in ("sweep", "simulate"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "exit codes: 0 success; 2 a usage, input or file error" in text and "3 a diverged" in text
        for option in (
            "--direction",
            "--j-max",
            "--profile-csv",
            "--trip-time",
            "--brake-deceleration",
            "--brake-delay",
            "--config",
        ):
            assert option in text, (command, option)
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    assert "status is 1 in the output" in " ".join(capsys.readouterr().out.split())


def test_simulate_divergence_exits_3_and_writes_nothing(tmp_path, capsys, monkeypatch):
    import jaxhoist as jh

    def diverged(*args, **kwargs):
        raise FloatingPointError("simulation diverged at t = 1.5 s (non-finite state)")

    monkeypatch.setattr(jh, "simulate", diverged)
    out = tmp_path / "run.npz"
    assert main(["simulate", "--t-end", "2", "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["jaxhoist: simulation diverged at t = 1.5 s (non-finite state); nothing written"]
    assert list(tmp_path.iterdir()) == []
