"""``python -m frictionstage.cli``: the command line."""

import sys

from frictionstage.cli import main

sys.exit(main())
