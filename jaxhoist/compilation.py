"""How jaxhoist's programs are compiled: XLA options for programs that compile longer than they run.

A run is two programs: the initial state (`jaxhoist.driver.start_impl`; milliseconds to run,
once per call) and the time stepping from it (seconds to run). On the CPU backend, XLA's older
fusion emitters (``xla_cpu_use_fusion_emitters=False``) compile the initial state's program in
55-70 % of the time (2-core CPU, warm process, two rounds each: one design 2.5-2.8 s against
1.5-2.1 s; 16 designs 2.5-3.3 s against 1.6-2.0 s; 64 parameter designs 3.0-4.3 s against
1.7-2.1 s), and its run time does not matter. The time stepping keeps XLA's defaults: compiled
the older way it compiled in 60-70 % of the time too but ran up to 1.3x slower (one descent,
side by side: 1.59 s against 1.21 s; a 64-design parameter sweep 1.2x).

The same options serve the programs of a tolerance design (`jaxhoist.design.allocate_tolerances`),
whose compilation is a large part of the command: its basis and verification sweeps
(`jaxhoist.superposition.basis_responses`) and its evaluations on the basis, which ran at the
same speed compiled either way (side by side, the P95 and its derivative over 64 drums: 7.8 ms
a call compiled the older way, 8.3 ms the current way) and compiled in 0.2 s instead of 0.5 s.
Derivatives of whole descents, whose compilation is most of their memory, take them too: the
forward-mode programs of the one-variable tolerance searches (`jaxhoist.roots.slope_program`:
time stepping included, at the same run time) and, through `jit_quick`, a user's derivative
(README: reverse mode over a full descent compiled in 275 MB instead of 915 MB).

The options are XLA debug options (``jax.jit(..., compiler_options=...)``): they apply to the
program being compiled only, not to a user's own programs. A program of yours that calls
`jaxhoist.simulate` inside ``jax.jit`` is compiled as one, with your options.

Across processes, `use_cache` keeps the compiled programs in a directory (JAX's persistent
compilation cache): a later process that runs the same configuration loads them instead of
compiling. Measured (2-core CPU, fresh processes, an empty cache then a second run):
``jaxhoist simulate`` of a full descent 10.9-12.4 s -> 5.2-5.6 s end to end, a 16-design
``jaxhoist sweep`` 16.7 s -> 9.2 s, ``jaxhoist tolerance --samples 64`` 22.2-24.5 s -> 17.1-17.5 s
(what remains is import, tracing and the runs themselves; benchmarks/RESULTS.md).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
from jax.experimental.compilation_cache import compilation_cache

from ._pytree import is_concrete

#: The XLA options of the programs that compile longer than they run (see the module docstring).
QUICK_OPTIONS: dict[str, Any] = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def quick_options() -> dict[str, Any]:
    """`QUICK_OPTIONS` where this jaxlib's compiler accepts them, else ``{}`` (XLA's defaults).

    Checked once, by compiling a trivial program with them (an XLA without the option refuses
    it with INVALID_ARGUMENT, a `jax.errors.JaxRuntimeError`; any other failure is raised); a
    GPU compiler accepts the CPU option and ignores it.
    """
    try:
        jax.jit(lambda x: x + 1.0, compiler_options=QUICK_OPTIONS).lower(1.0).compile()
    except jax.errors.JaxRuntimeError:  # the compiler refused them: XLA's defaults
        return {}
    return dict(QUICK_OPTIONS)


class LazyJit:
    """``jax.jit(fn, compiler_options=quick_options(), **jit_kwargs)``, built on first use, and
    called as plain ``jax.jit(fn, **jit_kwargs)`` inside a trace.

    A module-level program cannot ask the compiler at import (that would start JAX's backend
    before a user, or the command line, chooses the CPU device count), so the jitted function
    is made on the first call or ``lower``. Inside a user's ``jit`` (or ``grad``, whose
    linearisation stages the program) it is part of the user's program and JAX refuses options
    of its own (ValueError: "can only be passed to top-level jax.jit"): a call with any traced
    argument (any transformation, eager ``vmap`` and ``jvp`` included) takes the plain jitted
    function, and so does a call whose inputs are all closed over inside a trace (the
    refusal, caught).
    """

    def __init__(self, fn: Callable, **jit_kwargs: Any) -> None:
        self.fn, self.jit_kwargs = fn, jit_kwargs

    @functools.cached_property
    def jitted(self) -> Callable:
        """The jitted function with `quick_options` (made once)."""
        return jit_quick(self.fn, **self.jit_kwargs)

    @functools.cached_property
    def plain(self) -> Callable:
        """The jitted function with XLA's defaults (for calls inside a trace)."""
        return jax.jit(self.fn, **self.jit_kwargs)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if not is_concrete((args, kwargs)):
            return self.plain(*args, **kwargs)
        try:
            return self.jitted(*args, **kwargs)
        except ValueError as err:  # inside a trace with no traced argument (closed-over inputs)
            if "can only be passed to top-level" not in str(err):
                raise
            return self.plain(*args, **kwargs)

    def lower(self, *args: Any, **kwargs: Any) -> Any:
        """``jax.jit(...).lower`` of the jitted function (with `quick_options`)."""
        return self.jitted.lower(*args, **kwargs)  # type: ignore[attr-defined]


def jit_quick(fn: Callable, **jit_kwargs: Any) -> Callable:
    """``jax.jit`` of a program that compiles longer than it runs, with `quick_options` (call it
    at run time, not at import: see `LazyJit`)."""
    return jax.jit(fn, compiler_options=quick_options(), **jit_kwargs)


def use_cache(path: str | os.PathLike | None) -> Path | None:
    """Keep compiled programs in the directory ``path`` (JAX's persistent compilation cache).

    Every program of this process that compiles for longer than JAX's threshold
    (``jax_persistent_cache_min_compile_time_secs``, 1 s by default: all of jaxhoist's
    simulations and sweeps) is written there once compiled, and a program already there is
    loaded instead of compiled, in this process and in any later one (the key is the program,
    its options, the devices and the versions of jax and jaxlib). It is a process-wide JAX
    setting, as ``jax_enable_x64`` is: your own programs are cached too. It takes effect from
    the next compilation on, also after earlier ones; call it before `jaxhoist.compile_ahead`
    (a compilation already in flight may write to the previous cache, or to none). The
    environment variable ``JAX_COMPILATION_CACHE_DIR``, set before Python starts, does the same
    for every process.

    Only ever name a directory that no one else may write to: JAX runs what it loads from the
    cache as compiled code.

    Args:
        path: The cache directory (JAX creates it, with its parents, when it writes the first
            program; an existing one is added to, never cleared), or None to stop caching.

    Returns:
        The absolute path of the cache directory, or None.

    Raises:
        TypeError: ``path`` is not a str, a path or None.
        ValueError: ``path`` is empty, names an unknown user's home (``~user``), or it or its
            nearest existing parent is not a directory this process may write to.
    """
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"cache directory {path!r} must be a str, a path or None")
    folder = None if path is None else cache_folder(path)
    compilation_cache.set_cache_dir(None if folder is None else str(folder))
    # JAX decides once per process whether the cache is used (at its first compilation):
    # reset that decision so that a cache set (or unset) after earlier compilations applies.
    compilation_cache.reset_cache()
    return folder


def cache_folder(path: str | os.PathLike) -> Path:
    """The absolute cache directory of ``path`` for `use_cache`, checked but not created
    (nothing is written before a program is compiled: a command refused for its other inputs
    leaves no trace). ValueError as `use_cache` documents."""
    text = os.fspath(path)
    if text == "":
        raise ValueError("cache directory '' is empty: name a directory, or pass None to stop caching")
    try:
        folder = Path(text).expanduser().absolute()
    except RuntimeError as err:  # "~user" of no such user, or "~" without a home directory
        raise ValueError(f"cache directory {text!r}: {err}") from None
    existing = next(p for p in (folder, *folder.parents) if p.exists())
    if not existing.is_dir():
        raise ValueError(f"cache directory {str(folder)!r}: {str(existing)!r} exists and is not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"cache directory {str(folder)!r}: this process may not write to {str(existing)!r}")
    return folder
