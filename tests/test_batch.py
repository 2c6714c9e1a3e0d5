"""Batch sweeps: equal to one-at-a-time runs, chunked, sharded over (fake CPU) devices."""

import json
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh

CFG = jh.SolverConfig(t_end=2.0, record_every=20)


def test_sweep_equals_single_runs_and_chunks(paper_params, paper_profile, monkeypatch):
    # 14 s: design 4 (xi = 1.5e-3) goes slack at 11.9 s and re-tightens at 12.8 s (impacts,
    # restarts) while the design it is batched with stays tight: per-design branches exercised.
    from jaxhoist import driver

    cfg = CFG.replace(t_end=14.0, record_every=10)
    xs = jnp.array([0.0, 4e-4, 8e-4, 1.2e-3, 1.5e-3])
    devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(xs)
    choose, plans = driver.checkpoint_plan, []
    monkeypatch.setattr(driver, "checkpoint_plan", lambda *a: plans.append((a, choose(*a))) or plans[-1][1])
    jax.clear_caches()  # trace the sweep here, whatever ran before in this process
    res = jh.sweep(paper_params, paper_profile, devs, cfg, chunk_size=2)  # 3 chunks, the last one padded
    # The designs of a sweep nest their checkpoints ("auto"): 1400 records in 37 segments of 38.
    assert [(a[0], a[1], a[3], plan) for a, plan in plans] == [("auto", 1400, True, (38, 37))], plans
    assert res.tension_bottom.shape == (5, 1401, 2)
    for i in (0, 3, 4):
        one = jh.simulate(paper_params, paper_profile, jh.DriveDeviation.paper(xi=float(xs[i])), cfg)
        np.testing.assert_allclose(
            np.asarray(res.tension_bottom[i]), np.asarray(one.tension_bottom), rtol=1e-10, atol=1e-6
        )
        np.testing.assert_array_equal(np.asarray(res.slack[i]), np.asarray(one.slack))
    slack = np.asarray(res.slack[:, :, 1])
    assert slack[4].any() and not slack[3].any()
    assert (np.diff(slack[4].astype(int)) == -1).any()  # a re-tightening


def test_sweep_over_params_leaf(paper_params, paper_profile):
    m = jnp.array([18e3, 22e3])
    params = paper_params.replace(m_c=20e3)
    params = jax.tree_util.tree_map(lambda x: x, params)
    object.__setattr__(params, "m_c", m)  # a batched leaf, as jax.vmap would build it
    res = jh.sweep(params, paper_profile, jh.DriveDeviation.paper(xi=5e-4), CFG)
    # Static bottom tension m_c g / k at t = 0 (plus the small eq. 6 offset).
    np.testing.assert_allclose(np.asarray(res.tension_bottom[:, 0, 0]), np.asarray(m) * 9.81 / 2, rtol=2e-3)


def test_parameter_sweep_equals_single_runs(paper_params, paper_profile):
    # A parameter batch takes the element form of the load (jaxhoist.frames.load_form), a
    # single run the stacked [C | K] element blocks: two code paths, one answer.
    cfg = CFG.replace(t_end=0.5)
    m, qa = jnp.array([18e3, 22e3]), jnp.array([0.9, 1.1]) * paper_params.Qa
    params = jax.vmap(lambda a, b: paper_params.replace(m_c=a, Qa=b))(m, qa)
    dev = jh.DriveDeviation.paper(xi=5e-4)
    res = jh.sweep(params, paper_profile, dev, cfg)
    for i in range(2):
        one = jh.simulate(paper_params.replace(m_c=float(m[i]), Qa=qa[i]), paper_profile, dev, cfg)
        np.testing.assert_allclose(np.asarray(res.tension_bottom[i]), np.asarray(one.tension_bottom), rtol=1e-10)
        np.testing.assert_allclose(np.asarray(res.tension_top[i]), np.asarray(one.tension_top), rtol=1e-10)


def test_a_chunk_of_one_design_is_the_single_runs_program(paper_params, paper_profile):
    # Chunks of one design drop the batch forms (shared factors, dense load blocks): they run
    # what simulate runs, so every field equals simulate's bit for bit.
    cfg = CFG.replace(t_end=0.5)
    one = jax.devices()[:1]
    xs = [2e-4, 6e-4]
    devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.array(xs))
    res = jh.sweep(paper_params, paper_profile, devs, cfg, devices=one, chunk_size=1)
    heavy = jax.vmap(lambda m: paper_params.replace(m_c=m))(jnp.array([22e3]))  # a parameter batch of one
    res_p = jh.sweep(heavy, paper_profile, jh.DriveDeviation.paper(xi=xs[1]), cfg, devices=one)
    runs = [(res, i, paper_params, xs[i]) for i in range(2)] + [(res_p, 0, paper_params.replace(m_c=22e3), xs[1])]
    for batch, i, params, xi in runs:
        ref = jh.simulate(params, paper_profile, jh.DriveDeviation.paper(xi=xi), cfg)
        for name, a, b in zip(ref._fields, batch, ref, strict=True):
            if b is not None:  # (no equaliser: no strokes)
                np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b), err_msg=name)
    assert float(res_p.tension_bottom[0, 0, 0]) > float(res.tension_bottom[1, 0, 0]) + 1e3  # the heavier conveyance


def test_per_rope_fields_are_never_taken_as_a_batch(paper_params, paper_profile):
    # Two designs on a two-rope hoist: lobes (1, 2) per rope, unbatched, beside xi of shape
    # (2, 2). Rank decides (1-d deviation fields are per rope), never a length compared with k.
    # (t_end = 2 s: the single runs are then the finite-difference runs of test_driver's gradient
    # test, the same configuration and fields: one compiled program for both.)
    cfg = CFG.replace(record_every=10)
    xi = jnp.array([[0.0, 5e-4], [0.0, 1e-3]])
    devs = jh.DriveDeviation(kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=0.0, xi=xi)
    res = jh.sweep(paper_params, paper_profile, devs, cfg)
    for b in range(2):
        one = jh.simulate(
            paper_params,
            paper_profile,
            jh.DriveDeviation(kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=0.0, xi=xi[b]),
            cfg,
        )
        # the whole history, not just t = 0
        np.testing.assert_allclose(
            np.asarray(res.tension_bottom[b]), np.asarray(one.tension_bottom), rtol=1e-10, atol=1e-6
        )


def test_sweep_validates_batched_values(paper_params, paper_profile):
    bad = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.array([0.0, jnp.nan]))
    with pytest.raises(ValueError, match="DriveDeviation.xi"):
        jh.sweep(paper_params, paper_profile, bad, CFG)
    neg = jax.vmap(lambda k: jh.DriveDeviation.paper(kappa_s=k))(jnp.array([1e-3, -1e-3]))
    with pytest.raises(ValueError, match="DriveDeviation.kappa_s"):
        jh.sweep(paper_params, paper_profile, neg, CFG)


def test_sweep_errors(paper_params, paper_profile):
    with pytest.raises(ValueError, match="nothing to sweep"):
        jh.sweep(paper_params, paper_profile, jh.DriveDeviation.paper(), CFG)


def test_sharded_sweep_matches_unsharded_on_4_cpu_devices(cpu_devices_env):
    code = textwrap.dedent("""
        import os, json
        import jax, jax.numpy as jnp, numpy as np
        import jaxhoist as jh
        assert len(jax.devices()) == 4, jax.devices()
        xs = jnp.linspace(0.0, 1.5e-3, 6)
        devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(xs)
        cfg = jh.SolverConfig(t_end=1.0, record_every=50)
        P, prof = jh.HoistParams.paper(), jh.TrapezoidalProfile()
        assert jh.sweep_devices() == tuple(jax.devices()) and jh.sweep_devices(jax.devices()[:1]) is None
        a = jh.sweep(P, prof, devs, cfg)  # the default: sharded over every device
        b = jh.sweep(P, prof, devs, cfg, devices=jax.devices()[:1])
        c = jh.sweep(P, prof, devs, cfg, devices=jax.devices()[2:])
        T = np.asarray(b.tension_bottom)
        diff = lambda r: float(np.abs(np.asarray(r.tension_bottom) - T).max() / np.abs(T).max())
        print(json.dumps({"diff": max(diff(a), diff(c)), "shape": list(a.tension_bottom.shape)}))
    """)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=cpu_devices_env(4), timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    rep = json.loads(out.stdout.strip().splitlines()[-1])
    assert rep["shape"] == [6, 21, 2]
    # Identical up to round-off (each device vectorises its own share: measured 5e-14 relative).
    assert rep["diff"] <= 1e-12


def test_sweep_cli(tmp_path):
    from jaxhoist.cli import SWEEP_METRICS, main

    out, png = tmp_path / "s.npz", tmp_path / "s.png"
    assert main(["sweep", "--xi", "0:0.001:3", "--t-end", "6", "--out", str(out), "--plot", str(png), "--quiet"]) == 0
    d = np.load(out)
    for m in SWEEP_METRICS:
        assert d[m].shape == (3,)
    assert d["tension_imbalance"][0] < d["tension_imbalance"][2] and png.stat().st_size > 0
    assert main(["sweep", "--xi", "0:1", "--out", str(tmp_path / "x.npz")]) == 2


def test_compile_ahead_compiles_the_sweeps_program_once(paper_params, paper_profile, monkeypatch):
    # The program depends on the layout, not the values: compiled ahead for some deviations,
    # it runs a sweep of others without tracing (so without compiling) again.
    from jaxhoist import batch

    traces = []
    real, real_start = batch.advance_impl, batch.start_impl  # the run's program and the initial states'
    monkeypatch.setattr(batch, "advance_impl", lambda *a, **kw: traces.append(1) or real(*a, **kw))
    monkeypatch.setattr(batch, "start_impl", lambda *a, **kw: traces.append(0) or real_start(*a, **kw))
    cfg = CFG.replace(t_end=0.2, n_elements=2)  # a program of its own (no other test traces it)
    devs = lambda xs: jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(jnp.asarray(xs))
    ahead = jh.compile_ahead(paper_params, paper_profile, devs([0.0, 1e-3, 2e-3]), cfg)
    # (The initial states' program is shared by every run length: traced at most once here.)
    assert ahead.result(timeout=900) is None and traces.count(1) == 1 and traces.count(0) <= 1
    assert jh.compile_ahead(paper_params, paper_profile, devs([1e-4, 2e-4, 3e-4]), cfg) is ahead
    seen = list(traces)
    res = jh.sweep(paper_params, paper_profile, devs([5e-4, 0.0, 1e-3]), cfg)
    assert traces == seen
    # Static bottom tension m_c g / k at t = 0 (plus the small eq. 6 offset), every design.
    np.testing.assert_allclose(np.asarray(res.tension_bottom[:, 0, :]), paper_params.m_c * 9.81 / 2, rtol=2e-3)
    with pytest.raises(ValueError, match="chunk_size"):  # validated now, as sweep validates
        jh.compile_ahead(paper_params, paper_profile, devs([0.0, 1e-3]), cfg, chunk_size=0)
