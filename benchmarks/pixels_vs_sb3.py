"""PPO from pixels: advantage next to Stable-Baselines3's ``CnnPolicy`` PPO, equal settings, one machine.

Run from the repository root (needs the ``bench`` extra: ``pip install -e ".[bench]"``)::

    python benchmarks/pixels_vs_sb3.py                                  # 20k steps, 3 repeats, 1 thread
    python benchmarks/pixels_vs_sb3.py --steps 4096 --repeats 1         # smoke run
    python benchmarks/pixels_vs_sb3.py --threads 2 --json /tmp/pixels.json

What it measures: training throughput (environment steps per second of training wall time) and
the final evaluation return of PPO learning from images, in both libraries, on the same CPU.

The environment is ``GoalSideEnv`` of ``tests/envs/toy_envs.py``: a 3×36×36 ``uint8`` picture,
channels first, of a 5-cell track whose goal end (red) is drawn at random each episode, so the
policy must read the pixels to choose left or right (``Discrete(2)``); the best return is 0.9.
advantage gets it as ``toy_envs:GoalSideEnv`` (its own synchronous ``VecEnv``), SB3 as a
``DummyVecEnv`` of the same number of ``Monitor``-wrapped copies (what ``make_vec_env`` builds).
SB3 sees channels-first images (``is_image_space_channels_first``), so it adds no
``VecTransposeImage``; the script checks this and reports it.

Why the runs are comparable: one setting (:data:`HP`) is translated to both libraries:

- PPO: 8 envs × 128 steps per rollout, minibatch 256, 4 epochs, Adam (ε 1e-5 in both) at a
  constant learning rate 2.5e-4 (advantage ``anneal_lr=False``; SB3 takes a float), clip range 0.1
  (not annealed), entropy coefficient 0.01, value coefficient 0.5, global gradient norm clipped to
  0.5, γ 0.99, GAE λ 0.95, advantages normalized per minibatch, no value clipping, no target KL.
- Network: Nature CNN (Mnih et al. 2015: conv 32 8×8/4, 64 4×4/2, 64 3×3/1, ReLU, linear 512,
  ReLU) on pixels / 255, shared by actor and critic, then a linear policy head and a linear value
  head (advantage ``hidden_sizes=()``, SB3 ``net_arch=[]``), orthogonal init (gains √2, policy head
  0.01, value head 1, zero biases). The script checks that both encoders have the same layers and
  both networks the same number of parameters, and refuses to report otherwise. (advantage stores
  the two heads as one ``[2, 512, 2]`` layer whose value tower uses only column 0; the other
  column's 513 entries stay exactly zero, get no gradient and are not counted: checked too.)
- The same torch CPU threads in both (``--threads``, 1 by default: ``torch.set_num_threads``).

What is timed: only training, ``ppo.train(cfg, learner=...)`` in advantage and ``model.learn()``
in SB3 (``time.perf_counter``); building the envs, network and optimizer (``ppo.build`` /
``PPO(...)``) and evaluation are outside the timing. Each budget is rounded up to whole rollouts
of 1,024 steps alike (20,000 → 20,480 steps); steps/s uses the steps each library really took.
Each (library, repeat) job runs in a fresh subprocess of this script (``--worker``), so neither
library inherits the other's process-wide torch settings or warm caches; repeat r trains both
with seed r, and the order of the two alternates from one repeat to the next.

Evaluation: 20 deterministic episodes (advantage ``agent.actions``, SB3 ``predict(...,
deterministic=True)``), both through ``advantage.run.evaluate.evaluate`` on the same episode seeds;
a run's return is the mean over its episodes. Reported: medians over the repeats, and the ratio of
the median steps/s (advantage ÷ SB3).
"""

from __future__ import annotations

from typing import Any

if __package__:  # imported as benchmarks.pixels_vs_sb3, by the report that renders its committed tables
    from benchmarks import sidebyside
else:  # run as python benchmarks/pixels_vs_sb3.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

sidebyside.use_toy_envs()  # toy_envs.GoalSideEnv, for both libraries (and advantage's env name)

ENV = "toy_envs:GoalSideEnv"
LIBS = ("advantage", "sb3")
LABELS = {"advantage": "advantage", "sb3": "SB3"}
PACKAGES = ("advantage", "torch", "stable-baselines3", "gymnasium", "numpy")
EVAL_EPISODES = 20

HP = sidebyside.PPO_ATARI  # the one setting both libraries get


# --------------------------------------------------------------------------- worker (one job)
def layer_shapes(module: Any) -> list[list[int]]:
    """The weight shapes of a module's convolutions and linear layers, in order."""
    import torch

    return [
        list(m.weight.shape) for m in module.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)
    ]


def run_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    from toy_envs import GoalSideEnv

    from advantage.run.evaluate import evaluate

    cfg = sidebyside.advantage_ppo_config(
        HP,
        ENV,
        steps,
        seed,
        threads,
        encoder="nature_cnn",
        share_encoder=True,
        hidden_sizes=(),
        activation="relu",
        ortho_init=True,
        anneal_lr=False,
        anneal_clip=False,
    )
    learner, times = sidebyside.train_advantage(cfg)
    returns = evaluate(learner.agent.actions, lambda: GoalSideEnv(), EVAL_EPISODES, seed)
    return sidebyside.advantage_result(
        learner, times, returns.tolist(), encoder_layers=layer_shapes(learner.agent.net.front)
    )


def run_sb3(steps: int, seed: int, threads: int) -> dict[str, Any]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.preprocessing import is_image_space_channels_first
    from stable_baselines3.common.vec_env import VecTransposeImage
    from toy_envs import GoalSideEnv

    from advantage.run.evaluate import evaluate

    def build() -> Any:
        policy_kwargs = {
            "net_arch": [],
            "normalize_images": True,
            "share_features_extractor": True,
            "ortho_init": True,
            "features_extractor_kwargs": {"features_dim": 512},
        }
        venv = sidebyside.sb3_vec_env(GoalSideEnv, HP["num_envs"])
        return PPO("CnnPolicy", venv, **sidebyside.sb3_ppo_kwargs(HP, seed, policy_kwargs=policy_kwargs))

    model, times = sidebyside.train_sb3(build, steps, threads)
    returns = evaluate(
        lambda obs: model.predict(obs, deterministic=True)[0], lambda: GoalSideEnv(), EVAL_EPISODES, seed
    )
    venv = model.get_env()  # the DummyVecEnv built above, or SB3's VecTransposeImage around it
    transposed = isinstance(venv, VecTransposeImage)
    channels_first = is_image_space_channels_first((venv.venv if transposed else venv).observation_space)
    return sidebyside.sb3_result(
        model,
        times,
        returns.tolist(),
        encoder_layers=layer_shapes(model.policy.features_extractor),
        channels_first=bool(channels_first),
        vec_transpose_image=transposed,
    )


# --------------------------------------------------------------------------- driver
def table(summary: dict[str, Any], runs: sidebyside.Runs) -> str:
    med = summary["median"]
    sb3 = runs["sb3"][0]
    what = f"PPO from pixels, {summary['env']} (3×36×36 uint8, channels first), Nature CNN shared"
    columns = [
        "library",
        "params",
        "steps/s (median)",
        "steps/s per repeat",
        "eval return (median)",
        "eval per repeat",
    ]
    rows = [
        [
            LABELS[lib],
            f"{runs[lib][0]['params']:,}",
            f"{med[lib]['steps_per_s']:,.0f}",
            sidebyside.per_repeat(runs[lib], "steps_per_s", "{:,.0f}"),
            f"{med[lib]['eval_return']:.3f}",
            sidebyside.per_repeat(runs[lib], "eval_return", "{:.2f}"),
        ]
        for lib in LIBS
    ]
    rows.append(["**ratio advantage ÷ SB3**", "", f"**{summary['ratio_steps_per_s']:.2f}×**", "", "", ""])
    note = (
        f"SB3 obs channels-first: {sb3['channels_first']}; VecTransposeImage added: "
        f"{sb3['vec_transpose_image']}. "
    )
    return sidebyside.printed_table(summary, what, columns, rows, EVAL_EPISODES, best=0.9, note=note)


def main(argv: list[str] | None = None) -> None:
    args = sidebyside.parse_args(__doc__, LIBS, 20_000, argv)
    if args.worker:
        sidebyside.work(run_advantage if args.worker == "advantage" else run_sb3, args)
        return

    runs = sidebyside.run_repeats(__file__, LABELS, args.steps, args.repeats, args.threads)
    sidebyside.check_same_networks(runs, LABELS, "encoder_layers", "encoder")
    summary = sidebyside.summary(
        "ppo-pixels-goalside",
        ENV,
        PACKAGES,
        HP,
        runs,
        args,
        median_keys=("steps_per_s", "eval_return"),
        ratios={"ratio_steps_per_s": "steps_per_s"},
    )
    sidebyside.report(table(summary, runs), summary, args.json)


if __name__ == "__main__":
    main()
