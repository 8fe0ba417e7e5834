"""SAC from pixels: advantage next to Stable-Baselines3's ``CnnPolicy`` SAC, equal settings, one machine.

Run from the repository root (needs the ``bench`` extra: ``pip install -e ".[bench]"``)::

    python benchmarks/pixels_sac_vs_sb3.py                              # 5k steps, 3 repeats, 1 thread
    python benchmarks/pixels_sac_vs_sb3.py --steps 1000 --repeats 1     # smoke run
    python benchmarks/pixels_sac_vs_sb3.py --json benchmarks/results/pixels_sac_vs_sb3.json

What it measures: training throughput (environment steps per second of training wall time, each
step one gradient step) and the final evaluation return of SAC learning from images, in both
libraries, on the same CPU.

The environment is ``PixelTargetEnv(side=36)`` of ``tests/envs/toy_envs.py``: a 3×36×36 ``uint8``
picture, channels first, of a point and a target at one end of a line, drawn at random each
episode; the action (``Box(-1, 1, (1,))``) moves the point, the reward is minus its distance to
the target, 10 steps an episode. Random play returns about −4.8, standing still −4.0, reading the
picture about −0.5 or better.

One setting for both: one env, replay of 20,000 transitions (uint8 frames), 500 random steps
first, then one gradient step per env step on a minibatch of 64; Adam 3e-4 for actor, critics and
temperature (tuned, from 1, target entropy −1); τ 0.005, γ 0.99. Network: the Nature CNN (conv
32 8×8/4, 64 4×4/2, 64 3×3/1, linear 512, ReLU) on pixels / 255, one for actor and critics
(SB3 ``share_features_extractor=True``), then MLPs [256, 256] for the actor and each of the two
critics. The one difference, said as it is: advantage's critics' loss trains the shared encoder
and the actor reads its features detached (SAC-AE, DrQ-v2), while SB3 with a shared extractor
trains it with the actor's loss and gives the critics its features detached; SB3's target
critics also carry their own copy of the encoder, advantage's read the online one's features
(DrQ-v2). The script checks that both encoders have the same layers.

Timed: only training (``sac.train`` / ``model.learn``), in a fresh subprocess per (library,
repeat), the order alternating; evaluation: 20 deterministic episodes through
``advantage.run.evaluate.evaluate`` on the same episode seeds.
"""

from __future__ import annotations

from typing import Any

if __package__:  # imported as benchmarks.pixels_sac_vs_sb3, by the report that renders its committed tables
    from benchmarks import sidebyside
else:  # run as python benchmarks/pixels_sac_vs_sb3.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

sidebyside.use_toy_envs()

ENV = "toy_envs:PixelTargetEnv"
SIDE = 36
LIBS = ("advantage", "sb3")
LABELS = {"advantage": "advantage", "sb3": "SB3"}
PACKAGES = ("advantage", "torch", "stable-baselines3", "gymnasium", "numpy")
EVAL_EPISODES = 20
HP = {"buffer_size": 20_000, "learning_starts": 500, "batch_size": 64, "learning_rate": 3e-4, "tau": 0.005,
      "gamma": 0.99, "net_arch": [256, 256]}  # fmt: skip


def layer_shapes(module: Any) -> list[list[int]]:
    import torch

    return [
        list(m.weight.shape) for m in module.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)
    ]


def make_env() -> Any:
    from toy_envs import PixelTargetEnv

    return PixelTargetEnv(side=SIDE)


def run_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import time

    from advantage.algos import sac
    from advantage.run.evaluate import evaluate

    cfg = sidebyside.config_of(sac.SACConfig,
        env=ENV, env_kwargs={"side": SIDE}, encoder="nature_cnn", seed=seed, total_steps=steps,
        eval_episodes=0, device="cpu", torch_threads=threads, buffer_size=HP["buffer_size"],
        learning_starts=HP["learning_starts"], batch_size=HP["batch_size"], learning_rate=HP["learning_rate"],
        tau=HP["tau"], gamma=HP["gamma"], hidden_sizes=tuple(HP["net_arch"]),
    )  # fmt: skip
    t0 = time.perf_counter()
    learner = sac.build(cfg)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    learner = sac.train(cfg, learner=learner)
    times = {"setup_s": setup_s, "train_s": time.perf_counter() - t0}
    returns = evaluate(learner.agent.actions, make_env, EVAL_EPISODES, seed)
    online = [learner.agent.actor, learner.critic, learner.agent.encoder]
    return {
        **times,
        "steps": learner.step,
        "returns": returns.tolist(),
        "params": sum(p.numel() for m in online for p in m.parameters()),
        "encoder_layers": layer_shapes(learner.agent.encoder),
        "threads": threads,
    }


def run_sb3(steps: int, seed: int, threads: int) -> dict[str, Any]:
    from stable_baselines3 import SAC

    from advantage.run.evaluate import evaluate

    def build() -> Any:
        policy_kwargs = {
            "net_arch": HP["net_arch"],
            "share_features_extractor": True,
            "normalize_images": True,
            "features_extractor_kwargs": {"features_dim": 512},
        }
        venv = sidebyside.sb3_vec_env(make_env, 1)
        return SAC(
            "CnnPolicy", venv, buffer_size=HP["buffer_size"], learning_starts=HP["learning_starts"],
            batch_size=HP["batch_size"], learning_rate=HP["learning_rate"], tau=HP["tau"], gamma=HP["gamma"],
            train_freq=1, gradient_steps=1, policy_kwargs=policy_kwargs, seed=seed, device="cpu", verbose=0,
        )  # fmt: skip

    model, times = sidebyside.train_sb3(build, steps, threads)
    returns = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], make_env, EVAL_EPISODES, seed)
    online = [model.actor, model.critic]  # the shared extractor once (parameters() deduplicates)
    params = {id(p): p.numel() for m in online for p in m.parameters()}
    return sidebyside.sb3_result(
        model, times, returns.tolist(), encoder_layers=layer_shapes(model.actor.features_extractor)
    ) | {"params": sum(params.values())}


def table(summary: dict[str, Any], runs: sidebyside.Runs) -> str:
    med = summary["median"]
    what = f"SAC from pixels, {summary['env']} (3×{SIDE}×{SIDE} uint8), Nature CNN shared, MLPs [256, 256]"
    columns = ["library", "online params", "steps/s (median)", "steps/s per repeat", "eval return (median)",
               "eval per repeat"]  # fmt: skip
    rows = [
        [
            LABELS[lib],
            f"{runs[lib][0]['params']:,}",
            f"{med[lib]['steps_per_s']:,.1f}",
            sidebyside.per_repeat(runs[lib], "steps_per_s", "{:,.1f}"),
            f"{med[lib]['eval_return']:.2f}",
            sidebyside.per_repeat(runs[lib], "eval_return", "{:.2f}"),
        ]
        for lib in LIBS
    ]
    rows.append(["**ratio advantage ÷ SB3**", "", f"**{summary['ratio_steps_per_s']:.2f}×**", "", "", ""])
    adv = summary["runs"]["advantage"][0]
    runs_of = f"{summary['repeats']} repeat(s), {summary['threads']} torch thread(s)"
    title = f"{what}, {adv['steps']:,} steps, {runs_of}"

    def line(cells: list[str]) -> str:
        return "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"

    align = "|" + "|".join(["---"] + ["---:"] * (len(columns) - 1)) + "|"
    note = (
        f"Eval: {EVAL_EPISODES} deterministic episodes per run, same seeds in both (random play −4.8, "
        "reading the picture about −0.5)."
    )
    return "\n".join([title, f"CPU: {summary['cpu']}", "", line(columns), align, *map(line, rows), "", note])


def main(argv: list[str] | None = None) -> None:
    args = sidebyside.parse_args(__doc__, LIBS, 5_000, argv)
    if args.worker:
        sidebyside.work(run_advantage if args.worker == "advantage" else run_sb3, args)
        return
    runs = sidebyside.run_repeats(__file__, LABELS, args.steps, args.repeats, args.threads)
    a, b = runs["advantage"][0], runs["sb3"][0]
    if a["encoder_layers"] != b["encoder_layers"]:
        raise SystemExit(f"the encoders differ: {a['encoder_layers']} vs {b['encoder_layers']}")
    summary = sidebyside.summary(
        "sac-pixels-target", ENV, PACKAGES, HP, runs, args,
        median_keys=("steps_per_s", "eval_return"), ratios={"ratio_steps_per_s": "steps_per_s"},
    )  # fmt: skip
    sidebyside.report(table(summary, runs), summary, args.json)


if __name__ == "__main__":
    main()
