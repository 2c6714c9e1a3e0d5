"""The ``jaxhoist`` entry point: dispatch and one-line errors with exit codes.

Exit codes: 0 success, 2 a usage, input or file error (one line naming the option, field or
path; nothing written), 3 a simulation that diverged (``simulate``: nothing written; ``sweep``:
the output is written with ``status = 1`` for the diverged designs).
"""

from __future__ import annotations

import os
import sys
import warnings

from .. import limits
from ..compilation import use_cache
from .parser import DivergedDesigns, UsageError, build_parser
from .reporting import cmd_report
from .single import cmd_config, cmd_frequencies, cmd_simulate
from .studies import cmd_reproduce, cmd_sweep, cmd_tolerance

COMMANDS = {
    "report": cmd_report,
    "simulate": cmd_simulate,
    "frequencies": cmd_frequencies,
    "reproduce": cmd_reproduce,
    "sweep": cmd_sweep,
    "tolerance": cmd_tolerance,
    "config": cmd_config,
}


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (its type's name when it has none)."""
    text = " ".join(str(exc).split())
    if isinstance(exc, MemoryError):
        return f"out of memory{': ' + text if text else ''} (see jaxhoist.limits for the documented limits)"
    if isinstance(exc, RecursionError):
        return f"input nested too deeply ({text})"
    return text or type(exc).__name__


def _resource_exhausted(exc: BaseException) -> bool:
    """An XLA runtime error for an allocation that failed (the limits' estimate was too low)."""
    return type(exc).__name__ in ("XlaRuntimeError", "JaxRuntimeError") and "RESOURCE_EXHAUSTED" in str(exc)


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask; the CPU count elsewhere)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def use_cores(cores: int | None) -> None:
    """Give JAX one CPU device per core, so that sweeps shard over them (`jaxhoist.sweep_devices`).

    ``cores=None``: every usable core, unless the environment already chose a CPU device count
    (``JAX_NUM_CPU_DEVICES``, or ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS``).
    It takes effect only before the process's first JAX operation (``main`` called from a
    program that already ran JAX keeps that program's devices; an explicit ``--cores`` then
    warns). The command line is an application and may choose; the library never sets it.
    """
    import jax

    explicit = cores is not None
    if explicit:
        cores = limits.check_count("--cores", cores, usable_cores(), "CPU cores (those this process may use)")
    elif jax.config.values.get("jax_num_cpu_devices", -1) != -1 or "device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    else:
        cores = usable_cores()
    try:
        jax.config.update("jax_num_cpu_devices", cores)
    except RuntimeError:  # JAX already ran in this process: its devices are fixed
        if explicit:
            warnings.warn(f"--cores {cores} has no effect: JAX already ran in this process", stacklevel=2)


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``).

    Args:
        argv: the arguments after the program name.

    Returns:
        The exit code: 0 success, 2 a usage, input or file error, 3 a diverged simulation.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if hasattr(args, "cores"):  # the commands that sweep
            use_cores(args.cores)
        if getattr(args, "cache_dir", None) is not None:  # the commands that compile simulations
            use_cache(args.cache_dir)
        COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"jaxhoist: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(
            f"jaxhoist: {one_line(exc)}" + ("" if isinstance(exc, DivergedDesigns) else "; nothing written"),
            file=sys.stderr,
        )
        return 3
    except (ValueError, TypeError, OSError, OverflowError, MemoryError, RecursionError) as exc:
        print(f"jaxhoist: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if not _resource_exhausted(exc):
            raise
        print(f"jaxhoist: error: out of memory: {one_line(exc)[:300]}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
