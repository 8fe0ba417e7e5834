"""DQN on LunarLander-v3 over many seeds: advantage's runs and SB3's, seed by seed.

    python benchmarks/dqn_seeds.py run --update advantage --seeds 0 1 2 3 4 5 6 7 8 9
    python benchmarks/dqn_seeds.py run --update sb3 --seeds 0 1 2 3 4 5 6 7 8 9
    python benchmarks/dqn_seeds.py table

``vs_sb3.py``'s ``dqn-lunarlander`` setting (rl-baselines3-zoo's: 100k steps, 4 updates every 4
steps, hard target copy every 250) and its protocol (20 deterministic evaluation episodes seeded
from the run's seed), one seed at a time. ``advantage`` is the library as shipped (its loss
differentiated by autograd, ``dqn.loss``), ``sb3`` Stable-Baselines3's DQN. Rows go to
``results/dqn_lunarlander/<update>.json``, merged by seed. Two files there are from before the
loss change (issue 44), kept as measured: ``hand``, the closed-form update the library then
shipped (a hand-written backward and the fused Adam step), and ``autograd``, the same update in
``torch.autograd`` and ``torch.optim.Adam`` (equal to float rounding), run to see how far rounding
alone moves a run's outcome. ``table`` (and ``python -m benchmarks report``) shows every file kept.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "dqn_lunarlander"
UPDATES = ("advantage", "sb3")  # what ``run`` measures
KEPT = ("hand", "autograd", "advantage", "sb3")  # the table's columns, where a file holds them


def run(update: str, seeds: list[int]) -> None:
    import torch  # the measurement's own imports: the table reads only the kept files

    if __package__:
        from benchmarks.vs_sb3 import TorchSettings, machine_info, run_advantage, run_sb3, setting_for
    else:  # run as python benchmarks/dqn_seeds.py, this folder on sys.path
        from vs_sb3 import TorchSettings, machine_info, run_advantage, run_sb3, setting_for

    setting, torch_settings = setting_for("dqn-lunarlander", quick=False), TorchSettings()
    torch.set_num_threads(torch_settings.threads)  # as vs_sb3.py's workers (SB3 sets none itself)
    path, train = RESULTS / f"{update}.json", run_sb3 if update == "sb3" else run_advantage
    for seed in seeds:
        row = train(setting, seed, torch_settings)
        # read just before writing: other processes may be adding their seeds to the same file
        saved = json.loads(path.read_text()) if path.exists() else {"rows": {}}
        saved["rows"][str(seed)] = {"seed": seed, "wall_s": row["wall_s"], "returns": row["returns"]}
        saved["machine"] = machine_info()
        path.write_text(json.dumps(saved, indent=1) + "\n")
        mean = statistics.fmean(row["returns"])
        print(f"{update} seed {seed}: {mean:.1f} ({row['wall_s']:.0f} s)", flush=True)


def table(folder: Path = RESULTS) -> str:
    """Each kept file's mean evaluation return by seed, their median and mean, and how many
    seeds collapsed (a mean below 0)."""
    means: dict[str, dict[int, float]] = {}
    for update in KEPT:
        path = folder / f"{update}.json"
        if path.exists():
            rows = json.loads(path.read_text())["rows"].values()
            means[update] = {r["seed"]: statistics.fmean(r["returns"]) for r in rows}
    if not means:
        raise SystemExit(f"no results in {folder}; run `dqn_seeds.py run --update advantage --seeds 0` first")
    seeds = sorted({s for m in means.values() for s in m})
    lines = ["| seed | " + " | ".join(means) + " |", "|---:|" + "---:|" * len(means)]
    for seed in seeds:
        cells = [f"{m[seed]:.1f}" if seed in m else "" for m in means.values()]
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    for name, agg in (("median", statistics.median), ("mean", statistics.fmean)):
        lines.append(
            f"| **{name}** | " + " | ".join(f"**{agg(m.values()):.1f}**" for m in means.values()) + " |"
        )
    collapsed = [f"{sum(v < 0 for v in m.values())}/{len(m)}" for m in means.values()]
    lines.append("| below 0 | " + " | ".join(collapsed) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    one = sub.add_parser("run", help="train and evaluate these seeds")
    one.add_argument("--update", choices=UPDATES, required=True)
    one.add_argument("--seeds", type=int, nargs="+", required=True)
    sub.add_parser("table", help="the markdown table of what results/dqn_lunarlander/ holds")
    args = parser.parse_args()
    if args.command == "run":
        run(args.update, args.seeds)
    else:
        print(table())


if __name__ == "__main__":
    main()
