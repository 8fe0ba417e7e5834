"""The ``advantage`` command line: one module per command (train, eval, export, tune, plot, solve,
list), each owning its arguments (``add``) and its work (``run``). A command imports the heavier
parts it runs (optional extras, the exporter, Optuna) inside ``run``, so that the others start
without them.

Bad input is reported as one line naming the problem and the fix, with exit status 2,
and is caught before a run folder is created, so no half-made run is left behind.
"""

from __future__ import annotations

import gc
import os
import sys

from advantage.cli import eval as eval_command
from advantage.cli import export, plot, solve, train, tune
from advantage.cli import list as list_command
from advantage.cli.common import Parser, Reported, rank_prefix
from advantage.errors import TrainingError, UsageError

COMMANDS = {
    "train": train,
    "eval": eval_command,
    "export": export,
    "tune": tune,
    "plot": plot,
    "solve": solve,
    "list": list_command,
}


def parser() -> Parser:
    top = Parser(
        prog="advantage", description="Reinforcement learning: train, evaluate, export, tune, solve."
    )
    sub = top.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS.values():
        command.add(sub)
    return top


def console() -> int:
    """The ``advantage`` command as a process runs it (the console script, ``python -m advantage``)."""
    # What the imports made (torch's ~10^6 objects) lives as long as the process: set it aside
    # from the cyclic collector, whose full collections would traverse it again and again (one
    # costs ~0.35 s; a CartPole run of ~6 s CPU took one). Garbage freed by reference counts is
    # freed as before. Only here: a process that imports advantage as a library keeps its GC.
    gc.freeze()
    return main()


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
        return COMMANDS[args.command].run(args)
    except Reported:
        return 2
    except UsageError as exc:
        print(f"advantage: error: {rank_prefix()}{exc}", file=sys.stderr)
        return 2
    except TrainingError as exc:
        print(f"advantage: training stopped: {rank_prefix()}{exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("advantage: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `advantage list | head`: the reader left; stop writing quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
