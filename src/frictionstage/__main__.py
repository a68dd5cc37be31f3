"""``python -m frictionstage``: the command-line tool (:mod:`frictionstage.cli`)."""

import sys

from frictionstage.cli import main

sys.exit(main())
