"""``python -m jaxhoist.cli``: the ``jaxhoist`` command."""

import sys

from .app import main

sys.exit(main())
