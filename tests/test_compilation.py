from pathlib import Path

import jax
import numpy as np
import pytest

import jaxhoist as jh
from jaxhoist import compilation
from jaxhoist.driver import start_config, start_impl, start_program

#: XLA's current CPU fusion emitters, named explicitly: the test session's XLA_FLAGS choose the
#: older ones for every program (tests/conftest.py), so "the default" must be asked for.
NEW_EMITTERS = {"xla_cpu_use_fusion_emitters": True}


def _assert_same_leaves(a, b, rtol):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        x, y = np.asarray(x), np.asarray(y)
        scale = max(float(np.abs(y).max(initial=0.0)), 1e-300)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * scale)


def test_quick_options_fall_back_to_the_defaults_where_the_compiler_refuses_them(monkeypatch):
    assert compilation.quick_options() == compilation.QUICK_OPTIONS  # this jaxlib knows the option
    compilation.quick_options.cache_clear()
    monkeypatch.setattr(compilation, "QUICK_OPTIONS", {"xla_no_such_option_anywhere": True})
    try:
        assert compilation.quick_options() == {}  # XLA refused it: defaults, not an error
    finally:
        compilation.quick_options.cache_clear()
    # What a refused option does without the check: the compiler names it.
    with pytest.raises(Exception, match="xla_no_such_option_anywhere"):
        jax.jit(lambda x: x, compiler_options={"xla_no_such_option_anywhere": True}).lower(1.0).compile()


def test_the_initial_state_compiled_with_the_quick_options_equals_the_default_compile(paper_params, paper_profile):
    # The older emitters compile the same HLO: the initial state and its record agree to
    # round-off with the program compiled by the current emitters.
    cfg = start_config(jh.SolverConfig(slack="hard"))
    dev = jh.DriveDeviation.paper(5e-4)
    quick = start_program(paper_params, paper_profile, dev, cfg)
    new = jax.jit(start_impl, static_argnames=("cfg",), compiler_options=NEW_EMITTERS)(
        paper_params, paper_profile, dev, cfg
    )
    _assert_same_leaves(quick, new, rtol=1e-10)


def test_sweep_takes_compiler_options_and_refuses_bad_ones(paper_params, paper_profile):
    devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(np.array([1e-4, 4e-4]))
    cfg = jh.SolverConfig(t_end=0.2, record_every=10)
    one = jax.devices()[:1]
    a = jh.sweep(paper_params, paper_profile, devs, cfg, devices=one, compiler_options=NEW_EMITTERS)
    b = jh.sweep(paper_params, paper_profile, devs, cfg, devices=one, compiler_options=compilation.QUICK_OPTIONS)
    _assert_same_leaves(a.tension_bottom, b.tension_bottom, rtol=1e-10)
    assert float(np.abs(np.asarray(a.tension_bottom[1] - a.tension_bottom[0])).max()) > 1.0  # the designs differ
    for bad in (["xla_cpu_use_fusion_emitters"], {"xla_cpu_use_fusion_emitters": [False]}, {1: True}):
        with pytest.raises(TypeError, match="^compiler_options = "):
            jh.sweep(paper_params, paper_profile, devs, cfg, devices=one, compiler_options=bad)


def test_the_initial_state_inside_a_users_jit_grad_and_vmap(paper_params, paper_profile):
    # JAX refuses compiler options on a jit nested in another trace: inside one, the initial
    # state's program is the plain jitted function (traced arguments or closed-over ones alike).
    cfg = start_config(jh.SolverConfig(slack="hard"))

    def tension(xi):
        return start_program(paper_params, paper_profile, jh.DriveDeviation.paper(xi), cfg)[1].tension_bottom[1]

    top = float(tension(5e-4))
    np.testing.assert_allclose(float(jax.jit(tension)(5e-4)), top, rtol=1e-12)
    np.testing.assert_allclose(float(jax.jit(lambda: tension(5e-4))()), top, rtol=1e-12)  # nothing traced
    np.testing.assert_allclose(np.asarray(jax.vmap(tension)(np.array([5e-4, 5e-4]))), [top, top], rtol=1e-12)
    h = 1e-6
    fd = (tension(5e-4 + h) - tension(5e-4 - h)) / (2 * h)
    np.testing.assert_allclose(float(jax.grad(tension)(5e-4)), float(fd), rtol=1e-6)


BOGUS = {"xla_no_such_option_anywhere": True}


class _Stop(Exception):
    pass


def test_the_options_reach_the_programs_that_take_them(monkeypatch, paper_params, paper_profile):
    # An option XLA refuses shows where options are passed: the compiler names it.
    from jaxhoist import superposition

    monkeypatch.setattr(compilation, "quick_options", lambda: dict(BOGUS))
    with pytest.raises(Exception, match="xla_no_such_option_anywhere"):
        compilation.jit_quick(lambda x: x + 1.0)(1.0)
    fresh = compilation.LazyJit(start_impl, static_argnames=("cfg",))  # start_program's kind
    cfg = start_config(jh.SolverConfig(t_end=0.1))
    dev = jh.DriveDeviation.paper(5e-4)
    with pytest.raises(Exception, match="xla_no_such_option_anywhere"):
        fresh(paper_params, paper_profile, dev, cfg)
    # ... and inside a trace the plain program (no options) runs.
    t = jax.jit(lambda xi: fresh(paper_params, paper_profile, jh.DriveDeviation.paper(xi), cfg)[1].tension_bottom)
    assert np.all(np.isfinite(np.asarray(t(5e-4))))
    # The tolerance design's basis sweep takes them (its verification sweep shares the program).
    seen = {}

    def sweep(*args, **kwargs):
        seen.update(kwargs)
        raise _Stop

    monkeypatch.setattr(superposition, "quick_options", lambda: dict(BOGUS))
    monkeypatch.setattr(superposition, "sweep", sweep)
    with pytest.raises(_Stop):
        superposition.basis_responses(paper_params, paper_profile)
    assert seen["compiler_options"] == BOGUS
    devs = jax.vmap(lambda x: jh.DriveDeviation.paper(xi=x))(np.array([1e-4, 4e-4]))
    with pytest.raises(Exception, match="xla_no_such_option_anywhere"):  # the run's program
        jh.sweep(
            paper_params,
            paper_profile,
            devs,
            jh.SolverConfig(t_end=0.1),
            devices=jax.devices()[:1],
            compiler_options=BOGUS,
        )


def test_use_cache_refuses_what_is_not_a_directory_and_touches_nothing(tmp_path):
    taken = tmp_path / "notes.txt"
    taken.write_text("mine")
    with pytest.raises(ValueError, match="notes.txt' exists and is not a directory"):
        compilation.use_cache(taken)
    assert taken.read_text() == "mine"
    with pytest.raises(ValueError, match="is empty"):
        compilation.use_cache("")
    with pytest.raises(TypeError, match="must be a str, a path or None"):
        compilation.use_cache(3)
    with pytest.raises(ValueError, match="notes.txt' exists and is not a directory"):
        compilation.use_cache(taken / "below")  # under a file
    with pytest.raises(ValueError, match="~no-such-user-anywhere/x"):
        compilation.use_cache("~no-such-user-anywhere/x")
    assert list(tmp_path.iterdir()) == [taken]  # nothing created


def test_use_cache_takes_relative_paths_and_creates_nothing_before_a_compilation(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        folder = compilation.use_cache(Path("a") / "b")
        assert folder == tmp_path / "a" / "b" and jax.config.jax_compilation_cache_dir == str(folder)
        assert not (tmp_path / "a").exists()  # JAX creates it with the first program it writes
    finally:
        assert compilation.use_cache(None) is None  # this test process keeps no cache
    assert jax.config.jax_compilation_cache_dir is None


#: A fresh process: one program compiled before the cache is set (JAX decides once whether a
#: process uses its cache: `use_cache` must reset that), then a short run with the cache.
CACHED_RUN = """
import sys, jax, numpy as np
import jaxhoist as jh
jax.jit(lambda x: x + 1.0)(1.0)  # a compilation before the cache is set
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # every program, on any machine
hits = []
jax.monitoring.register_event_listener(lambda name, **kw: hits.append(name) if name.endswith("cache_hits") else None)
print(jh.compilation.use_cache(sys.argv[1]))
cfg = jh.SolverConfig(t_end=0.05, n_elements=2, record_every=10)
r = jh.simulate(jh.HoistParams.paper(), jh.TrapezoidalProfile(), jh.DriveDeviation.paper(5e-4), cfg)
np.save(sys.argv[2], np.asarray(r.tension_bottom))
print(len(hits))
"""


@pytest.mark.slow
def test_a_second_process_loads_the_cached_programs(tmp_path):
    import subprocess
    import sys

    cache = tmp_path / "xla" / "cache"  # missing parents are created
    outs = []
    for i in range(2):
        proc = subprocess.run(
            [sys.executable, "-c", CACHED_RUN, str(cache), str(tmp_path / f"t{i}.npy")],
            capture_output=True,
            text=True,
            check=True,
        )
        folder, hits = proc.stdout.split()[-2:]
        assert folder == str(cache)
        outs.append((int(hits), sorted(p.name for p in cache.glob("*-cache"))))  # the programs
    (hits0, files0), (hits1, files1) = outs
    assert hits0 == 0 and any("advance_impl" in f for f in files0)  # compiled and written
    assert hits1 == len(files0) and files1 == files0  # every one loaded, nothing compiled again
    np.testing.assert_array_equal(np.load(tmp_path / "t1.npy"), np.load(tmp_path / "t0.npy"))
