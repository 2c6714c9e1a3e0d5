"""The ``jaxhoist`` entry point: dispatch and one-line errors with exit codes.

Exit codes: 0 success, 2 a usage, input or file error (one line naming the option, field or
path; nothing written), 3 a simulation that diverged (``simulate``: nothing written; ``sweep``:
the output is written with ``status = 1`` for the diverged designs).
"""

from __future__ import annotations

import sys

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
