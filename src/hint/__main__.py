"""``python -m hint ...`` is the ``hint`` command."""

import sys

from hint.cli import main

sys.exit(main())
