"""``python -m maryland.runtime.cli``: the ``maryland`` command."""

import sys

from .main import main

sys.exit(main())
