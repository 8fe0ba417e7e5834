"""``python -m advantage`` runs the command line."""

import sys

from advantage.run.cli import main

sys.exit(main())
