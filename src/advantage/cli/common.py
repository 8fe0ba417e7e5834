"""What the commands share: the parser that reports bad input as a UsageError, the checkpoint a
run folder names, a DD-PPO rank's prefix, how values and env names are shown.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, NoReturn

from advantage.errors import UsageError

CHECKPOINT_NAMES = ("latest", "best")


ENCODER_FLAG_HELP = (
    "the run's encoder if it is package.module:Class (a checkpoint imports no module you did not name)"
)


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see `{self.prog} --help`)")


class Reported(Exception):
    """A DD-PPO job's bad input, which rank 0 has reported: every rank exits 2 without a line."""


def rank_prefix() -> str:
    from advantage import distributed

    group = distributed.group()
    return f"rank {group.rank}: " if group.world > 1 and not group.is_main else ""


def slug(env: str) -> str:
    return env.replace(":", "-").replace("/", "-").replace(".", "-")


def show(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(map(str, value)) + "]"
    if isinstance(value, dict):
        return "{}" if not value else json.dumps(value)
    return "None" if value is None else str(value)


def read_run_checkpoint(args: argparse.Namespace, command: str) -> tuple:
    """(path, module, config, tensors, metadata) of the checkpoint ``--checkpoint`` names in the run,
    read as untrusted data; a module env or encoder only if ``--env`` / ``--encoder`` names it."""
    from advantage.tools.load import Named, read_checkpoint

    path = checkpoint_path(args.run_dir, args.checkpoint)
    named = Named(
        args.env,
        args.encoder,
        f"`advantage {command} {args.run_dir} --env NAME`",
        f"`advantage {command} {args.run_dir} --encoder NAME`",
    )
    return path, *read_checkpoint(path, named)


def checkpoint_path(target: Path, name: str) -> Path:
    if target.is_file():
        return target
    if not target.is_dir():
        raise UsageError(f"{target} does not exist; pass a run folder or a checkpoint file")
    if name not in CHECKPOINT_NAMES:
        raise UsageError(f"--checkpoint must be latest or best, got '{name}'")
    path = target / "checkpoints" / f"{name}.safetensors"
    if not path.is_file():
        raise UsageError(f"{target} has no {name} checkpoint (no {path}); is it a run folder?")
    return path
