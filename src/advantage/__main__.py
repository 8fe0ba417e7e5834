"""``python -m advantage`` runs the command line."""

import sys

from advantage.cli import main

sys.exit(main())
