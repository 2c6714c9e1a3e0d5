"""Bad input, divergence, case files, safe output and determinism (issue: robustness)."""

import json
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxhoist as jh
from jaxhoist import casefile as case_io
from jaxhoist.cli import main

P = jh.HoistParams.paper()

# (constructor, kwargs, field named in the message)
API_CASES = [
    (jh.HoistParams.paper, dict(rho=0.0), "rho"),
    (jh.HoistParams.paper, dict(rho=-11.5), "rho"),
    (jh.HoistParams.paper, dict(J=float("nan")), "J"),
    (jh.HoistParams.paper, dict(Qa=-1.0), "Qa"),
    (jh.HoistParams.paper, dict(Qd=0.0), "Qd"),
    (jh.HoistParams.paper, dict(Qb=1e7, Qc=1e7), "Qa\\*Qd"),
    (jh.HoistParams.paper, dict(zeta_u=-1e-4), "zeta_u"),
    (jh.HoistParams.paper, dict(m_c=0.0), "m_c"),
    (jh.HoistParams.paper, dict(m_c=[1.0, 2.0]), "m_c"),
    (jh.HoistParams.paper, dict(k_c=-5.0), "k_c"),
    (jh.HoistParams.paper, dict(R=0.0), "R"),
    (jh.HoistParams.paper, dict(g=float("inf")), "g"),
    (jh.HoistParams.paper, dict(Qa=[1e8, 1e8, 1e8]), "Qa"),
    (jh.HoistParams.paper, dict(d="wide"), "d"),
    (jh.HoistParams.paper, dict(n_ropes=0), "n_ropes"),
    (jh.TrapezoidalProfile, dict(l0=-1.0), "l0"),
    (jh.TrapezoidalProfile, dict(l_max=20.0), "l_max"),
    (jh.TrapezoidalProfile, dict(v_max=0.0), "v_max"),
    (jh.TrapezoidalProfile, dict(a_max=-1.0), "a_max"),
    (jh.ConstantLength, dict(length=0.0), "length"),
    (jh.DriveDeviation, dict(kappa_s=-1e-3), "kappa_s"),
    (jh.DriveDeviation, dict(lobes=1.5), "lobes"),
    (jh.DriveDeviation, dict(lobes=-1), "lobes"),
    (jh.DriveDeviation, dict(xi=float("nan")), "xi"),
    (jh.SolverConfig, dict(n_elements=0), "n_elements"),
    (jh.SolverConfig, dict(n_elements=2.5), "n_elements"),
    (jh.SolverConfig, dict(dt=0.0), "dt"),
    (jh.SolverConfig, dict(t_end=-1.0), "t_end"),
    (jh.SolverConfig, dict(record_every=0), "record_every"),
    (jh.SolverConfig, dict(slack="loose"), "slack"),
    (jh.SolverConfig, dict(beta=0.7), "beta"),
    (jh.SolverConfig, dict(temperature=0.0), "temperature"),
    (jh.SolverConfig, dict(formulation="exact"), "formulation"),
]


@pytest.mark.parametrize(
    "ctor,kwargs,field", API_CASES, ids=[f"{c.__name__}-{f}-{i}" for i, (c, _, f) in enumerate(API_CASES)]
)
def test_bad_api_input_names_the_field(ctor, kwargs, field):
    with pytest.raises(ValueError, match=field):
        ctor(**kwargs)


CLI_CASES = [
    (["simulate", "--dt", "0", "--out", "x.npz"], "dt"),
    (["simulate", "--t-end", "-3", "--out", "x.npz"], "t_end"),
    (["simulate", "--n-elements", "-2", "--out", "x.npz"], "n_elements"),
    (["simulate", "--l-max", "10", "--out", "x.npz"], "l_max"),
    (["simulate", "--a-max", "-1", "--out", "x.npz"], "a_max"),
    (["simulate", "--kappa-s", "-0.1", "--out", "x.npz"], "kappa_s"),
    (["simulate", "--config", "missing.toml", "--out", "x.npz"], "missing.toml"),
    (["simulate", "--config", "bad_key.toml", "--out", "x.npz"], "params.rhoo"),
    (["simulate", "--config", "bad_type.toml", "--out", "x.npz"], "solver.n_elements"),
    (["simulate", "--config", "bad_toml.toml", "--out", "x.npz"], "invalid TOML"),
    (["simulate", "--from", "nothing.npz", "--out", "x.npz"], "nothing.npz"),
    (["sweep", "--xi", "a:b:c", "--out", "x.npz"], "--xi"),
    (["sweep", "--out", "x.npz"], "grid"),
    (["tolerance", "--limit", "2", "--out", "x.json"], "limit"),
    (["frequencies", "--count", "0", "--out", "x.npz"], "count"),
    (["simulate", "--config", "bad_form.toml", "--out", "x.npz"], "formulation"),
]


@pytest.mark.parametrize("argv,word", CLI_CASES, ids=[c[1] for c in CLI_CASES])
def test_bad_cli_input_exits_2_with_one_line(argv, word, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad_key.toml").write_text("[params]\nrhoo = 11.5\n")
    (tmp_path / "bad_type.toml").write_text('[solver]\nn_elements = "five"\n')
    (tmp_path / "bad_toml.toml").write_text("[params\nrho = \n")
    (tmp_path / "bad_form.toml").write_text('[solver]\nformulation = "exact"\n')
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "x.json").exists()


@pytest.mark.slow
def test_forced_divergence_is_detected_with_its_time(tmp_path):
    # gamma < 1/2 makes Newmark unconditionally unstable (negative numerical damping); a
    # large step makes it blow up within seconds.
    cfg = jh.SolverConfig(dt=0.02, record_every=1, gamma=0.05, t_end=60.0, initial="zero")
    with pytest.raises(FloatingPointError, match=r"diverged at t = \d"):
        jh.simulate(P, jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=1e-3), cfg)
    # Inside jit nothing can raise: the result carries the flag and the time.
    import jax

    res = jax.jit(lambda x: jh.simulate(P, jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=x), cfg))(1e-3)
    assert int(res.status) == 1 and 0 < float(res.first_bad_time) < 60.0
    # A stable run (test_driver's jit/vmap test runs the same single run: one compiled program).
    ok_cfg = jh.SolverConfig(t_end=1.0, record_every=50)
    ok = jh.simulate(P, jh.TrapezoidalProfile(), jh.DriveDeviation.paper(xi=1e-3), ok_cfg)
    assert int(ok.status) == 0 and np.isnan(float(ok.first_bad_time))
    # The CLI exits 3 and writes nothing.
    case = tmp_path / "unstable.toml"
    case.write_text('[solver]\ndt = 0.02\ngamma = 0.05\nt_end = 60.0\nrecord_every = 1\ninitial = "zero"\n')
    out = tmp_path / "run.npz"
    assert main(["simulate", "--config", str(case), "--out", str(out), "--quiet"]) == 3
    assert not out.exists()


def test_case_file_round_trip_and_overrides(tmp_path, capsys):
    assert main(["config", "--paper"]) == 0
    text = capsys.readouterr().out
    case_file = tmp_path / "case.toml"
    case_file.write_text(text.replace("xi = [0.0, 0.001]", "xi = [0.0, 0.0005]"))
    assert case_io.load(case_file)["deviation"]["xi"] == [0.0, 0.0005]
    a = tmp_path / "a.npz"
    argv = ["simulate", "--config", str(case_file), "--t-end", "0.2", "--n-elements", "2", "--out", str(a), "--quiet"]
    assert main(argv) == 0
    meta = json.loads(str(np.load(a)["meta"]))
    assert meta["case"]["deviation"]["xi"] == [0.0, 0.0005] and meta["case"]["solver"]["t_end"] == 0.2
    # Repeat the run from its own output: identical series.
    b = tmp_path / "b.npz"
    assert main(["simulate", "--from", str(a), "--out", str(b), "--quiet"]) == 0
    np.testing.assert_array_equal(np.load(a)["tension_bottom"], np.load(b)["tension_bottom"])
    # A command-line option overrides the file.
    c = tmp_path / "c.npz"
    assert main(["simulate", "--from", str(a), "--xi", "0.001", "--out", str(c), "--quiet"]) == 0
    assert json.loads(str(np.load(c)["meta"]))["case"]["deviation"]["xi"] == [0.0, 0.001]


def test_crash_mid_write_leaves_no_partial_file(tmp_path, monkeypatch):
    from jaxhoist import io

    out = tmp_path / "run.npz"

    def boom(*args, **kwargs):
        raise KeyboardInterrupt("simulated crash while writing")

    monkeypatch.setattr(io.np, "savez", boom)
    with pytest.raises(KeyboardInterrupt):
        io.save_npz(out, {"x": np.ones(3)}, {"a": 1})
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    io.save_npz(out, {"x": np.ones(3)}, {"a": 1})
    with pytest.raises(FileExistsError):
        io.save_npz(out, {"x": np.zeros(3)}, {"a": 2})
    io.save_npz(out, {"x": np.zeros(3)}, {"a": 2}, overwrite=True)
    assert np.load(out)["x"].sum() == 0.0


@pytest.mark.slow
def test_bit_identical_run_to_run(tmp_path):
    code = (
        "import jaxhoist as jh, numpy as np, sys; r = jh.simulate(jh.HoistParams.paper(), jh.TrapezoidalProfile(), "
        "jh.DriveDeviation.paper(xi=0.0015), jh.SolverConfig(t_end=14.0)); "
        "np.save(sys.argv[1], np.concatenate([np.asarray(r.tension_bottom).ravel(), "
        "np.asarray(r.torque_top).ravel()]))"
    )
    outs = []
    for i in range(2):
        path = tmp_path / f"r{i}.npy"
        subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=300)
        outs.append(np.load(path))
    assert outs[0].tobytes() == outs[1].tobytes()


_valid_params = st.fixed_dictionaries(
    {
        "rho": st.floats(2.0, 30.0),
        "Qa": st.floats(1e8, 5e8),
        "Qd": st.floats(1e4, 5e4),  # Qa Qd > Qb Qc
        "m_c": st.floats(5e3, 4e4),
        "d": st.floats(0.1, 1.0),
        "k_c": st.floats(1e4, 2e6),
    }
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_valid_params, st.floats(0.0, 2e-3), st.floats(0.0, 2e-3), st.floats(-np.pi, np.pi))
def test_valid_input_constructs(kw, xi, kappa, alpha):
    p = jh.HoistParams.paper(**kw)
    jh.DriveDeviation(kappa_s=kappa, lobes=jnp.array([1.0, 2.0]), alpha=alpha, xi=jnp.array([0.0, xi]))
    assert p.n_ropes == 2


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_valid_params, st.floats(0.0, 2e-3), st.floats(0.0, 2e-3))
def test_short_simulation_is_finite_and_constrained(kw, xi, kappa):
    # One compiled function for all examples: parameters are traced leaves, config static.
    p = jh.HoistParams.paper(**kw)
    dev = jh.DriveDeviation(kappa_s=kappa, lobes=jnp.array([1.0, 2.0]), alpha=0.0, xi=jnp.array([0.0, xi]))
    r = jh.simulate(p, jh.TrapezoidalProfile(), dev, jh.SolverConfig(t_end=0.5, record_every=25))
    assert int(r.status) == 0
    for name in ("tension_bottom", "tension_top", "conveyance_acc"):
        assert np.isfinite(np.asarray(getattr(r, name))).all()
    assert float(np.max(np.asarray(r.constraint_residual))) < 1e-12


@pytest.mark.parametrize(
    "xi,kappa,field",
    [(np.nan, 1e-3, "DriveDeviation.xi"), (1e-3, -1e-3, "DriveDeviation.kappa_s"), (np.inf, 1e-3, "DriveDeviation.xi")],
)
def test_sweep_validates_deviations_built_under_vmap(xi, kappa, field):
    import time

    import jax

    build = jax.vmap(lambda x, k: jh.DriveDeviation.paper(xi=x, kappa_s=k))
    devs = build(jnp.array([0.0, xi]), jnp.array([1e-3, kappa]))
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=field):
        jh.sweep(P, jh.TrapezoidalProfile(), devs, jh.SolverConfig(t_end=6.0, n_elements=2))
    assert time.perf_counter() - t0 < 1.0  # refused before anything is compiled


@pytest.mark.parametrize(
    "ctor,kwargs,field",
    [
        (jh.HoistParams.paper, dict(Qa=1.746e8 + 1j), "Qa"),
        (jh.HoistParams.paper, dict(rho=np.array([11.5, 11.5 + 1j])), "rho"),
        (jh.DriveDeviation, dict(xi=np.array([0, 1e-3 + 1e-3j])), "xi"),
        (jh.DriveDeviation, dict(alpha=1j), "alpha"),
        (jh.TrapezoidalProfile, dict(l0=30 + 0j), "l0"),
        (jh.SCurveProfile, dict(a_max=1 + 1j), "a_max"),
        (jh.ConstantLength, dict(duration=10j), "duration"),
        (jh.TabulatedProfile, dict(t=np.array([0, 1, 2, 3]) + 0j, l=np.array([1.0, 2, 3, 4])), "t"),
        (jh.EmergencyStop, dict(base=jh.TrapezoidalProfile(), t_trip=1 + 1j, deceleration=2.0), "t_trip"),
        (jh.EmergencyStop, dict(base=jh.TrapezoidalProfile(), t_trip=1.0, deceleration=2.0, delay=0.1j), "delay"),
    ],
    ids=lambda x: x if isinstance(x, str) else None,
)
def test_complex_input_is_refused_naming_the_field(ctor, kwargs, field):
    with pytest.raises(TypeError, match=rf"{field}.*complex") as info:
        ctor(**kwargs)
    assert "\n" not in str(info.value)
