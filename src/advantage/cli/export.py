"""``advantage export``: a trained policy as an ONNX file, checked against PyTorch."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from advantage.cli.common import ENCODER_FLAG_HELP, read_run_checkpoint
from advantage.errors import UsageError


def add(sub: Any) -> None:
    """The ``advantage export`` subcommand and its arguments."""
    ex = sub.add_parser("export", help="export a trained policy to ONNX")
    ex.add_argument("run_dir", type=Path, help="a run folder or a checkpoint file")
    ex.add_argument("--onnx", type=Path, required=True, metavar="OUT.onnx", help="the file to write")
    ex.add_argument("--value", action="store_true", help="also output the value V(s) (DQN: max Q)")
    ex.add_argument("--checkpoint", default="latest", help="latest | best (default latest)")
    ex.add_argument("--env", metavar="NAME", help="the run's env if it is package.module:Name")
    ex.add_argument("--encoder", metavar="NAME", help=ENCODER_FLAG_HELP)


def run(args: argparse.Namespace) -> int:
    from advantage.tools.export import export_onnx
    from advantage.tools.load import with_checks

    if args.onnx.suffix != ".onnx":
        raise UsageError(f"--onnx names the file to write, ending in .onnx; got {args.onnx}")
    path, module, cfg, tensors, meta = read_run_checkpoint(args, "export")
    agent = with_checks(lambda: module.load_agent(cfg, tensors))
    worst = export_onnx(meta["algo"], cfg.task.env, agent, args.onnx, value=args.value, step=meta["step"])
    print(
        f"{meta['algo']} on {cfg.task.env} at step {meta['step']:,} ({path.name}) exported to {args.onnx}; "
        f"onnxruntime against PyTorch on sample observations: max |difference| {worst:.2e}"
    )
    return 0
