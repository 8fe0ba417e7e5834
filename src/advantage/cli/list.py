"""``advantage list``: the algorithms and their tuned presets."""

from __future__ import annotations

import argparse
from typing import Any

from advantage import algos
from advantage.run.config import presets


def add(sub: Any) -> None:
    """The ``advantage list`` subcommand and its arguments."""
    ls = sub.add_parser("list", help="algorithms and their tuned presets")
    ls.add_argument("algos", nargs="*", metavar="ALGO", help="only these algorithms (default: all)")
    ls.add_argument("--envs", action="store_true", help="also list the registered Gymnasium ids")


def run(args: argparse.Namespace) -> int:
    for name in args.algos:
        algos.get(name)  # an unknown name: UsageError listing the known ones
    print("algorithms:")
    for name, (_, text) in sorted(algos.ALGOS.items()):
        if args.algos and name not in args.algos:
            continue
        envs = sorted(presets(name))
        print(f"  {name:<10} {text}")
        print(f"  {'':<10} tuned presets: {', '.join(envs) if envs else '(none)'}")
    if args.envs:
        import gymnasium as gym

        print("registered Gymnasium environments:")
        for env_id in sorted(gym.registry):
            print(f"  {env_id}")
    return 0
