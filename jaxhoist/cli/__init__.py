"""The ``jaxhoist`` command line: ``simulate``, ``reproduce``, ``frequencies``, ``sweep``,
``tolerance`` and ``config``.

Modules: :mod:`~jaxhoist.cli.parser` (options), :mod:`~jaxhoist.cli.cases` (a case from the
options), :mod:`~jaxhoist.cli.single` (one run: simulate, frequencies, config),
:mod:`~jaxhoist.cli.studies` (reproduce, sweep, tolerance), :mod:`~jaxhoist.cli.app` (the
entry point and its one-line error handling).
"""

from .app import main
from .parser import RESULT_KEYS, build_parser
from .studies import REPRODUCE_FILES, SWEEP_METRICS

__all__ = ["REPRODUCE_FILES", "RESULT_KEYS", "SWEEP_METRICS", "build_parser", "main"]
