"""The ``jaxhoist`` command line: ``simulate``, ``reproduce``, ``frequencies``, ``sweep``,
``tolerance`` and ``config``.

Modules: `jaxhoist.cli.parser` (options), `jaxhoist.cli.cases` (a case from the
options), `jaxhoist.cli.single` (one run: simulate, frequencies, config),
`jaxhoist.cli.studies` (reproduce, sweep, tolerance), `jaxhoist.cli.app` (the
entry point and its one-line error handling).
"""

from .app import main
from .parser import RESULT_KEYS, build_parser
from .studies import REPRODUCE_FILES, SWEEP_METRICS

__all__ = ["REPRODUCE_FILES", "RESULT_KEYS", "SWEEP_METRICS", "build_parser", "main"]
