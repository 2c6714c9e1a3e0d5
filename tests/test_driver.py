"""End-to-end behaviour of the constrained Newmark simulation (short horizons)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhoist as jh


def test_static_equilibrium_stays_at_rest(paper_params):
    # Frozen length, no deviation, static start: nothing may move (A = 0 to round-off).
    res = jh.simulate(
        paper_params,
        jh.ConstantLength(500.0, duration=2.0),
        jh.DriveDeviation(),
        jh.SolverConfig(dt=1e-3, record_every=10),
    )
    # Round-off of the 55x55 LU (condition ~1e7) accumulates over 2000 steps: allow 1e-8.
    for name in ("tension_bottom", "tension_top", "conveyance_disp"):
        x = np.asarray(getattr(res, name))
        np.testing.assert_allclose(x, np.broadcast_to(x[0], x.shape), rtol=1e-8, atol=1e-12, err_msg=name)
    assert np.abs(np.asarray(res.conveyance_acc)).max() < 1e-7
    # The static bottom tension is m_c g / k plus the small eq. (6) offset Qb phi (docs/model.md, "Outputs").
    T = np.asarray(res.tension_bottom[0])
    assert np.all(np.abs(T - 20e3 * 9.81 / 2) < 500.0)
    # Top tension of the static state: weight of the rope below plus the conveyance share (eq. 4),
    # up to the same Qb-coupling offset.
    np.testing.assert_allclose(np.asarray(res.tension_top[0]), 11.5 * 9.81 * 500 + 98100.0, rtol=5e-3)


def test_symmetric_ropes_respond_identically(paper_params, paper_profile):
    dev = jh.DriveDeviation(kappa_s=1e-3, lobes=1.0, alpha=0.3, xi=5e-4)  # same on both drums
    res = jh.simulate(paper_params, paper_profile, dev, jh.SolverConfig(t_end=5.0))
    T = np.asarray(res.tension_bottom)
    np.testing.assert_allclose(T[:, 0], T[:, 1], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(res.torque_top[:, 0]), np.asarray(res.torque_top[:, 1]), rtol=1e-9)
    assert np.abs(np.asarray(res.conveyance_disp[:, 2])).max() < 1e-14  # phi_c = 0
    assert np.ptp(T[:, 0]) > 1e3  # the response is not trivial


def test_constraints_hold_at_every_step_on_tight_ropes(paper_params, paper_profile):
    res = jh.simulate(
        paper_params, paper_profile, jh.DriveDeviation.paper(xi=5e-4), jh.SolverConfig(t_end=20.0, record_every=1)
    )
    assert not np.asarray(res.slack).any()
    assert np.asarray(res.constraint_residual).max() < 1e-12  # metres / radians


def test_time_step_convergence_paper_case(paper_params, paper_profile):
    """xi = 0.001, first 20 s, dt = 2, 1, 0.5 ms.

    The conveyance rotation phi_c converges at the second order of average-acceleration
    Newmark. The bottom tension (strain at x = l) also carries rope modes of hundreds of
    rad/s that are not time-resolved at these steps (phase error), so its pointwise
    differences fall slowly; its 1 s means converge to a few newtons.
    """
    out = {}
    for dt in (2e-3, 1e-3, 5e-4):
        out[dt] = jh.simulate(
            paper_params,
            paper_profile,
            jh.DriveDeviation.paper(xi=1e-3),
            jh.SolverConfig(dt=dt, t_end=20.0, record_every=int(round(0.01 / dt))),
        )
    a, b, c = (out[k] for k in (2e-3, 1e-3, 5e-4))
    phi = lambda r: np.asarray(r.conveyance_disp)[:, 2]
    d1, d2 = np.abs(phi(a) - phi(b)).max(), np.abs(phi(b) - phi(c)).max()
    assert 1.7 < np.log2(d1 / d2) < 2.3, (d1, d2)
    mean1s = lambda r: np.asarray(r.tension_bottom)[1:].reshape(20, 100, 2).mean(axis=1)
    e1, e2 = np.abs(mean1s(a) - mean1s(b)).max(), np.abs(mean1s(b) - mean1s(c)).max()
    assert e2 < e1 and e2 < 10.0, (e1, e2)  # N, i.e. 1e-4 of the static tension
    inst = np.abs(np.asarray(b.tension_bottom) - np.asarray(c.tension_bottom)).max()
    assert inst < 0.003 * 98.1e3, inst


# The two gradient tests differentiate the same program (one compile of the forward and the
# reverse pass, which dominates their cost): one configuration and one deviation structure.
GRAD_CFG = jh.SolverConfig(t_end=2.0, record_every=10)


def _drum2_error(xi):
    """Out-of-roundness 1e-3 with lobes (1, 2), radius error ``xi`` on drum 2 only."""
    return jh.DriveDeviation(
        kappa_s=1e-3, lobes=jnp.array([1.0, 2.0]), alpha=0.0, xi=jnp.stack([jnp.zeros_like(xi), xi])
    )


def test_gradient_wrt_xi_matches_finite_differences(paper_params, paper_profile):
    def metric(xi):
        res = jh.simulate(paper_params, paper_profile, _drum2_error(xi), GRAD_CFG)
        return jnp.mean(res.tension_bottom[:, 1] - res.tension_bottom[:, 0])

    xi0, h = 5e-4, 1e-6
    grad = float(jax.grad(metric)(xi0))
    fd = (float(metric(xi0 + h)) - float(metric(xi0 - h))) / (2 * h)
    assert abs(grad - fd) <= 1e-6 * abs(fd), (grad, fd)
    assert fd < 0  # more rope paid out on drum 2 -> rope 2 carries less


def test_jit_and_vmap_over_deviation(paper_params, paper_profile):
    cfg = jh.SolverConfig(t_end=1.0, record_every=50)
    xs = jnp.array([0.0, 1e-3])
    run = jax.jit(
        jax.vmap(lambda x: jh.simulate(paper_params, paper_profile, jh.DriveDeviation.paper(xi=x), cfg).tension_bottom)
    )
    batched = np.asarray(run(xs))
    single = np.asarray(jh.simulate(paper_params, paper_profile, jh.DriveDeviation.paper(xi=1e-3), cfg).tension_bottom)
    np.testing.assert_allclose(batched[1], single, rtol=1e-12)


def test_zero_start_option_and_profile_hold(paper_params, paper_profile):
    cfg = jh.SolverConfig(t_end=1.0, initial="zero")
    res = jh.simulate(paper_params, paper_profile, jh.DriveDeviation(), cfg)
    np.testing.assert_allclose(np.asarray(res.conveyance_disp[0]), 0.0, atol=1e-15)
    # Past the end of the profile the length holds at l_max.
    l, v, a = paper_profile.kinematics(jnp.array([112.0, 130.0]))
    np.testing.assert_allclose(np.asarray(l), 1566.0, rtol=1e-14)
    assert float(jnp.abs(v).max()) == 0.0 and float(jnp.abs(a).max()) == 0.0


def test_non_finite_run_raises_with_time(paper_params):
    # A run that really goes non-finite: a NaN drum deviation enters at t = 0 through e(t).
    dev = jh.DriveDeviation.paper(xi=1e-3)
    object.__setattr__(dev, "alpha", jnp.array([0.0, jnp.nan]))  # bypass validation, as a traced input would
    cfg = jh.SolverConfig(t_end=0.05, record_every=1)
    with pytest.raises(FloatingPointError, match=r"diverged at t = 0 s"):
        jh.simulate(paper_params, jh.ConstantLength(100.0, 0.1), dev, cfg)
    # Under jit it cannot raise: the status says it, and the first bad time.
    res = jax.jit(lambda d: jh.simulate(paper_params, jh.ConstantLength(100.0, 0.1), d, cfg))(dev)
    assert int(res.status) == 1 and float(res.first_bad_time) == 0.0
    # A finite run with one NaN sample: raise_if_diverged names that sample's time.
    from jaxhoist.result import raise_if_diverged

    # (The drums of ``dev`` without the NaN: the same program as the first run.)
    good = jh.simulate(paper_params, jh.ConstantLength(100.0, 0.1), jh.DriveDeviation.paper(xi=1e-3), cfg)
    broken = good._replace(tension_bottom=good.tension_bottom.at[5, 0].set(jnp.nan))
    with pytest.raises(FloatingPointError, match="t = 0.005"):
        raise_if_diverged(broken)


def test_gradient_of_a_diverged_or_nan_run_is_nan(paper_params, paper_profile):
    def metric(xi):
        return jnp.mean(jh.simulate(paper_params, paper_profile, _drum2_error(xi), GRAD_CFG).tension_bottom[:, 1])

    g = jax.grad(metric)
    assert np.isfinite(float(g(5e-4)))
    assert np.isnan(float(g(jnp.nan)))


def test_public_functions_have_docstrings():
    import inspect

    import jaxhoist

    missing = []
    for modname in (
        "driver",
        "checkpoints",
        "stepping",
        "contact",
        "recording",
        "result",
        "solver",
        "batch",
        "kkt",
        "modal",
        "constraints",
        "newmark",
        "assembly",
        "elements",
        "params",
        "deviation",
        "motion",
    ):
        mod = __import__(f"jaxhoist.{modname}", fromlist=["x"])
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                if not (obj.__doc__ or "").strip():
                    missing.append(f"{modname}.{name}")
    assert not missing, missing
    assert jaxhoist.__version__ != "0+unknown"


def test_smooth_contact_converges_to_rigid_when_tight(paper_params, paper_profile):
    # In a tight case the smooth contact is a stiff link of compliance delta / T_ref, with
    # delta proportional to the temperature: the response tends to the always-tight one
    # linearly in the temperature.
    cfg = jh.SolverConfig(t_end=3.0, record_every=20)
    dev = jh.DriveDeviation.paper(xi=5e-4)
    off = np.asarray(jh.simulate(paper_params, paper_profile, dev, cfg.replace(slack="off")).tension_bottom)
    errs = []
    for temp in (1e-2, 1e-3):
        sm = jh.simulate(paper_params, paper_profile, dev, cfg.replace(slack="smooth", temperature=temp))
        errs.append(np.abs(np.asarray(sm.tension_bottom) - off).max())
        assert np.asarray(sm.mask).min() > 0.98 and not np.asarray(sm.slack).any()
    assert 7 < errs[0] / errs[1] < 13, errs
    assert errs[1] < 50.0  # N


@pytest.mark.slow
def test_smooth_contact_follows_hard_switching_through_slack(paper_params, paper_profile):
    cfg = jh.SolverConfig(t_end=20.0)
    dev = jh.DriveDeviation.paper(xi=0.0015)
    hard = jh.simulate(paper_params, paper_profile, dev, cfg)
    smooth = jh.simulate(paper_params, paper_profile, dev, cfg.replace(slack="smooth", temperature=1e-3))
    f_h, f_s = np.asarray(hard.slack).mean(0), np.asarray(smooth.slack).mean(0)
    assert f_h[1] > 0.2 and abs(f_h[1] - f_s[1]) < 0.01
    T_h, T_s = np.asarray(hard.tension_bottom), np.asarray(smooth.tension_bottom)
    assert abs(T_h[:, 0].max() - T_s[:, 0].max()) < 0.01 * T_h[:, 0].max()


def test_interval_mean_recording(paper_params, paper_profile):
    # record="mean": each sample after t = 0 is the mean of the record_every steps ending at it.
    cfg = jh.SolverConfig(t_end=0.2, n_elements=3, record_every=1)
    dev = jh.DriveDeviation.paper(xi=5e-4)
    point = jh.simulate(paper_params, paper_profile, dev, cfg)
    mean = jh.simulate(paper_params, paper_profile, dev, cfg.replace(record="mean", record_every=10))
    assert np.asarray(mean.t).shape == (21,)
    np.testing.assert_allclose(np.asarray(mean.t), np.asarray(point.t)[::10], rtol=1e-15)
    for name in (
        "length",
        "tension_bottom",
        "tension_top",
        "torque_top",
        "torque_bottom",
        "conveyance_disp",
        "conveyance_acc",
        "mask",
        "deviation",
    ):
        x = np.asarray(getattr(point, name))
        m = np.asarray(getattr(mean, name))
        np.testing.assert_allclose(m[0], x[0], rtol=1e-15, err_msg=name)  # t = 0: the initial state
        ref = x[1:].reshape((20, 10) + x.shape[1:]).mean(axis=1)
        np.testing.assert_allclose(m[1:], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max(), err_msg=name)
    res = np.asarray(point.constraint_residual)[1:].reshape(20, 10).max(axis=1)
    # Pure round-off (~3e-18 m) in both runs, whose programs round differently (plans of 1 and of
    # 10 steps at once): the interval maximum agrees with the steps' maximum to that level.
    assert res.max() < 1e-15
    np.testing.assert_allclose(np.asarray(mean.constraint_residual)[1:], res, rtol=0, atol=1e-16)
    # Booleans: slack if any step of the interval was slack, valid only if all steps were.
    from jaxhoist.recording import accumulate, interval_start, reduce_interval

    first = jax.tree_util.tree_map(lambda x: x[:1], point)
    recs = [
        first._replace(slack=jnp.asarray(s), valid=jnp.asarray(v))
        for s, v in (([[False, True]], [True]), ([[False, False]], [False]))
    ]
    acc = interval_start(jax.eval_shape(lambda: recs[0]))
    for r in recs:
        acc = accumulate(acc, r)
    out = reduce_interval(acc, 2)
    assert np.asarray(out.slack).tolist() == [[False, True]] and np.asarray(out.valid).tolist() == [False]


def test_split_branch_only_where_a_jump_falls_inside_a_step():
    from jaxhoist.frames import JUMP_TOLERANCE, steps_split

    prof = jh.TrapezoidalProfile()  # jumps at 0, 16, 96, 112 s
    assert not steps_split(prof, 1e-3, 112.0)  # all on the 1 ms grid
    assert steps_split(prof, 0.7e-3, 112.0)  # 16 s / 0.7 ms = 22857.14 steps: inside a step
    assert not steps_split(prof, 0.7e-3, 10.0)  # ... but past the end of a 10 s run
    # Within the tolerance of a grid time counts as on the grid, as in the step itself.
    near = jh.TrapezoidalProfile(a_max=16.0 / (16.0 + 0.3 * JUMP_TOLERANCE))
    assert not steps_split(near, 1e-3, 112.0)
    assert steps_split(jh.TrapezoidalProfile(a_max=16.0 / 16.0005), 1e-3, 112.0)


def test_chunked_run_equals_one_call(paper_params, paper_profile, monkeypatch):
    # simulate(progress=True) runs equal chunks of one compiled length, the last one only
    # partly used (``count``), and each chunk pads its last checkpoint segment: 233 records in
    # chunks of 12 (19 full, one of 5), segments of 4 records (the last padded). The padded
    # records must neither advance the state nor reach the result. The one call ("auto"
    # checkpoints) is one segment of all 233 records. (Two elements per rope and 2 ms steps
    # keep the compiled programs small.)
    from jaxhoist import driver
    from jaxhoist.checkpoints import segment_plan

    cfg = jh.SolverConfig(n_elements=2, dt=2e-3, t_end=0.466, record_every=1, slack="hard")
    assert segment_plan(12) == (4, 3)  # padded
    plans = []  # what each traced advance chose: (mode, records, batched) -> plan

    choose = driver.checkpoint_plan

    def spy(mode, n, state_bytes, batched):
        plans.append(((mode, n, batched), choose(mode, n, state_bytes, batched)))
        return plans[-1][1]

    monkeypatch.setattr(driver, "checkpoint_plan", spy)
    dev = jh.DriveDeviation.paper(0.0015)
    one = jh.simulate(paper_params, paper_profile, dev, cfg)
    chunked = jh.simulate(paper_params, paper_profile, dev, cfg, progress=True)
    assert plans == [(("auto", 233, False), (233, 1)), (("auto", 12, True), (4, 3))], plans
    assert one.t.shape == chunked.t.shape == (234,)
    np.testing.assert_allclose(np.asarray(chunked.t), np.arange(234) * 2e-3, rtol=0, atol=1e-12)
    for name in ("tension_bottom", "conveyance_acc", "torque_top"):
        a, b = np.asarray(getattr(one, name)), np.asarray(getattr(chunked, name))
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-9 * np.abs(a).max(), err_msg=name)
    assert np.ptp(np.asarray(one.tension_bottom)) > 1e2  # the response is not trivial
    # The skipped records leave the state alone: 5 of 12 records end where 5 of 5 do.
    from jaxhoist.driver import advance, split_needed, start

    state, _ = start(paper_params, paper_profile, dev, cfg)
    split = split_needed(paper_profile, cfg)
    part, recs = advance(paper_params, paper_profile, dev, cfg, state, 12, 0, split=split, count=5)
    # Nested segments both (a chunk always nests; one segment of all records is another loop
    # structure, equal to ~1e-14 only).
    nested = cfg.replace(checkpoint="segments")
    whole, _ = advance(paper_params, paper_profile, dev, nested, state, 5, 0, split=split)
    for a, b in zip(jax.tree_util.tree_leaves(part), jax.tree_util.tree_leaves(whole)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.any(np.asarray(recs.tension_bottom)[5:])  # zeros past ``count``
    # A chunk forced to one segment ("records") skips its padded records alike.
    flat = cfg.replace(checkpoint="records")
    part_flat, recs_flat = advance(paper_params, paper_profile, dev, flat, state, 12, 0, split=split, count=5)
    for a, b in zip(jax.tree_util.tree_leaves((part_flat, recs_flat)), jax.tree_util.tree_leaves((part, recs))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12 * np.abs(np.asarray(b)).max())
    assert not np.any(np.asarray(recs_flat.tension_bottom)[5:])
    # `simulate` runs the initial state and the run from it as two programs, `run` as one: the
    # same arithmetic. The first program's static key leaves out the run's length and its
    # recording, so that every run length shares it.
    from jaxhoist.driver import run, start_config

    single = run(paper_params, paper_profile, dev, cfg, 233, split=split)
    for name in ("tension_bottom", "conveyance_acc", "torque_top", "slack"):
        a, b = np.asarray(getattr(single, name)), np.asarray(getattr(one, name))
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max(), err_msg=name)
    other = cfg.replace(t_end=2.0, record_every=10, record="mean", checkpoint="segments")
    assert start_config(other) == start_config(cfg) and hash(start_config(other)) == hash(start_config(cfg))
    assert start_config(cfg.replace(slack="off", temperature=0.1)) == start_config(cfg)
    # ... which is sound only while "off" and "hard" start alike: compiled each under its own key.
    from jaxhoist.driver import start_program

    for a, b in zip(
        jax.tree_util.tree_leaves(start_program(paper_params, paper_profile, dev, cfg.replace(slack="off"))),
        jax.tree_util.tree_leaves(start_program(paper_params, paper_profile, dev, cfg)),
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert start_config(cfg.replace(dt=1e-3)) != start_config(cfg) != start_config(cfg.replace(slack="smooth"))
