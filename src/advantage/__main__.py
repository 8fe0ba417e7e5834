"""``python -m advantage`` runs the command line."""

import sys

from advantage.cli import console

sys.exit(console())
