"""The ``jaxhoist`` entry point: dispatch and one-line errors with exit codes.

Exit codes: 0 success, 2 a usage, input or file error (one line naming the option, field or
path), 3 a simulation that diverged (nothing written).
"""

from __future__ import annotations

import sys

from .parser import UsageError, build_parser
from .single import cmd_config, cmd_frequencies, cmd_simulate
from .studies import cmd_reproduce, cmd_sweep, cmd_tolerance

COMMANDS = {
    "simulate": cmd_simulate,
    "frequencies": cmd_frequencies,
    "reproduce": cmd_reproduce,
    "sweep": cmd_sweep,
    "tolerance": cmd_tolerance,
    "config": cmd_config,
}


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"jaxhoist: error: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"jaxhoist: {exc}; nothing written", file=sys.stderr)
        return 3
    except (ValueError, TypeError, OSError, OverflowError, MemoryError) as exc:
        print(f"jaxhoist: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
