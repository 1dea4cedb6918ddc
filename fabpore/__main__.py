"""``python -m fabpore`` runs the command-line tool."""

import sys

from fabpore.cli import main

sys.exit(main())
