import sys
from pathlib import Path

# tests/envs/toy_envs.py is importable as `toy_envs` (also by the CLI in subprocesses: see cli tests).
TOY_ENVS = Path(__file__).parent / "envs"
sys.path.insert(0, str(TOY_ENVS))
