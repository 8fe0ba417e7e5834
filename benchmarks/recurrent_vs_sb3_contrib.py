"""Recurrent PPO: advantage's LSTM PPO next to sb3-contrib's ``RecurrentPPO``, equal settings, one machine.

Run from the repository root (needs the ``bench`` extra: ``pip install -e ".[bench]"``)::

    python benchmarks/recurrent_vs_sb3_contrib.py                            # 100k steps, 3 repeats, 1 thread
    python benchmarks/recurrent_vs_sb3_contrib.py --steps 2048 --repeats 1   # smoke run
    python benchmarks/recurrent_vs_sb3_contrib.py --threads 2 --json /tmp/recurrent.json

What it measures: the training wall time (and steps per second of it) and the final evaluation
return of PPO with an LSTM policy, in both libraries, on the same CPU, and the ratio of the wall
times (advantage ÷ sb3-contrib; the goal is ≤ 0.5×).

The environment is ``MaskedCartPole`` of ``tests/envs/toy_envs.py``: CartPole-v1 without its
velocities, observing only (cart position, pole angle), so the policy must remember past
observations to balance the pole (rl-baselines3-zoo's CartPoleNoVel-v1; best return 500).
advantage gets it as ``toy_envs:MaskedCartPole`` (its own synchronous ``VecEnv``), sb3-contrib
as a ``DummyVecEnv`` of the same number of ``Monitor``-wrapped copies (what ``make_vec_env``
builds).

Why the runs are comparable: one setting (:data:`HP`, rl-baselines3-zoo's ``ppo_lstm`` entry for
CartPoleNoVel-v1) is translated to both libraries:

- PPO: 8 envs × 32 steps per rollout, minibatch 256 (the whole rollout: one gradient step per
  epoch), 20 epochs, Adam (ε 1e-5 in both), learning rate 1e-3 and clip range 0.2, both annealed
  linearly to 0 (advantage ``anneal_lr``/``anneal_clip``; sb3-contrib ``lambda f: 1e-3 * f`` and
  ``lambda f: 0.2 * f`` of its remaining progress), entropy coefficient 0, value coefficient 0.5,
  global gradient norm clipped to 0.5, γ 0.98, GAE λ 0.8, advantages normalized per minibatch, no
  value clipping, no target KL. (The schedules differ by one iteration: advantage uses the
  fraction left *before* an iteration, 1 → 1/N, sb3-contrib the fraction left after its rollout,
  1 − 1/N → 0.)
- Network: no encoder (the raw 2 observations), then one LSTM of hidden size 64 for the actor
  and another for the critic (advantage ``share_encoder=False``; sb3-contrib
  ``enable_critic_lstm=True, shared_lstm=False``), each followed by one ReLU layer of 64 (advantage
  ``hidden_sizes=(64,)``; sb3-contrib ``net_arch=dict(pi=[64], vf=[64])``) and a linear policy
  or value head, PyTorch's default init in both (``ortho_init=False``). Both reset the LSTM state
  to zeros at episode starts and train on the rollout's sequences from their stored initial
  states. The script checks that both built the same LSTMs and the same number of parameters, and
  refuses to report otherwise. (advantage stores the two heads as one ``[2, 64, 2]`` layer whose
  value tower uses only column 0; the other column's 65 entries stay exactly zero, get no gradient
  and are not counted: checked too.)
- The same torch CPU threads in both (``--threads``, 1 by default: ``torch.set_num_threads``).

What is timed: only training, ``ppo.train(cfg, learner=...)`` in advantage and ``model.learn()``
in sb3-contrib (``time.perf_counter``); building the envs, network and optimizer (``ppo.build`` /
``RecurrentPPO(...)``) and evaluation are outside the timing. The budget is rounded up to whole
rollouts of 256 steps and both libraries get the rounded number (100,000 → 100,096 steps), so
sb3-contrib's schedules end at exactly 0 instead of going below it. Each (library, repeat) job
runs in a fresh subprocess of this script (``--worker``), so neither library inherits the other's
process-wide torch settings or warm caches; repeat r trains both with seed r, and the order of
the two alternates from one repeat to the next.

Evaluation: 10 deterministic episodes, episode i of repeat r reset with the seed
``episode_seed(r + EVAL_SEED_OFFSET, i, 0)`` in both: advantage through
``advantage.run.evaluate.evaluate(..., memory=True)`` (its ``agent.actions`` carries the LSTM
state), sb3-contrib by running the episodes here with ``predict(obs, state=state,
episode_start=..., deterministic=True)``, carrying the state it returns. A run's return is the
mean over its episodes. Reported: medians over the repeats, and the ratios of the median wall
times and of the median steps/s (advantage ÷ sb3-contrib).
"""

from __future__ import annotations

from typing import Any

if (
    __package__
):  # imported as benchmarks.recurrent_vs_sb3_contrib, by the report that renders its committed tables
    from benchmarks import sidebyside
else:  # run as python benchmarks/recurrent_vs_sb3_contrib.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

sidebyside.use_toy_envs()  # toy_envs.MaskedCartPole, for both libraries (and advantage's env name)

ENV = "toy_envs:MaskedCartPole"
LIBS = ("advantage", "sb3_contrib")
LABELS = {"advantage": "advantage", "sb3_contrib": "sb3-contrib"}
PACKAGES = ("advantage", "torch", "stable-baselines3", "sb3-contrib", "gymnasium", "numpy")
EVAL_EPISODES = 10
GOAL_WALL_RATIO = 0.5

# The one setting both libraries get (sb3-contrib's names; rl-zoo ppo_lstm, CartPoleNoVel-v1).
HP: dict[str, Any] = {
    "num_envs": 8,
    "n_steps": 32,
    "batch_size": 256,
    "n_epochs": 20,
    "learning_rate": 1e-3,  # annealed linearly to 0
    "clip_range": 0.2,  # annealed linearly to 0
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "gamma": 0.98,
    "gae_lambda": 0.8,
    "normalize_advantage": True,
    "lstm_hidden_size": 64,
    "net_arch": [64],  # one hidden layer after each LSTM, actor and critic alike
    "ortho_init": False,
    "activation": "relu",
}
ROLLOUT = HP["num_envs"] * HP["n_steps"]


# --------------------------------------------------------------------------- worker (one job)
def lstm_layers(module: Any) -> list[list[int]]:
    """``[input size, hidden size, layers]`` of each LSTM in a module, in order."""
    import torch

    return [
        [m.input_size, m.hidden_size, m.num_layers] for m in module.modules() if isinstance(m, torch.nn.LSTM)
    ]


def run_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    from toy_envs import MaskedCartPole

    from advantage.run.evaluate import evaluate

    cfg = sidebyside.advantage_ppo_config(
        HP,
        ENV,
        steps,
        seed,
        threads,
        memory="lstm",
        memory_size=HP["lstm_hidden_size"],
        share_encoder=False,
        hidden_sizes=tuple(HP["net_arch"]),
        activation=HP["activation"],
        ortho_init=HP["ortho_init"],
        anneal_lr=True,
        anneal_clip=True,
    )
    learner, times = sidebyside.train_advantage(cfg)
    returns = evaluate(learner.agent.actions, MaskedCartPole, EVAL_EPISODES, seed, True)
    return sidebyside.advantage_result(
        learner, times, returns.tolist(), lstm_layers=lstm_layers(learner.agent.net)
    )


def sb3_contrib_returns(model: Any, seed: int) -> list[float]:
    """``EVAL_EPISODES`` deterministic episodes, one after another, carrying the LSTM state; episode
    i starts from the seed advantage's ``evaluate`` gives its env i."""
    import numpy as np
    from toy_envs import MaskedCartPole

    from advantage.envs.vec import episode_seed
    from advantage.run.evaluate import EVAL_SEED_OFFSET

    env = MaskedCartPole()
    returns = []
    try:
        for i in range(EVAL_EPISODES):
            obs, _ = env.reset(seed=episode_seed(seed + EVAL_SEED_OFFSET, i, 0))
            state, start, total, done = None, np.ones(1, dtype=bool), 0.0, False
            while not done:
                action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(int(action))
                start = np.zeros(1, dtype=bool)
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
    finally:
        env.close()
    return returns


def run_sb3_contrib(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import torch
    from sb3_contrib import RecurrentPPO
    from toy_envs import MaskedCartPole

    lr, clip = HP["learning_rate"], HP["clip_range"]

    def build() -> Any:
        policy_kwargs = {
            "ortho_init": HP["ortho_init"],
            "activation_fn": torch.nn.ReLU,
            "lstm_hidden_size": HP["lstm_hidden_size"],
            "n_lstm_layers": 1,
            "enable_critic_lstm": True,
            "shared_lstm": False,
            "net_arch": {"pi": list(HP["net_arch"]), "vf": list(HP["net_arch"])},
        }
        venv = sidebyside.sb3_vec_env(MaskedCartPole, HP["num_envs"])
        kwargs = sidebyside.sb3_ppo_kwargs(
            HP,
            seed,
            learning_rate=lambda f: lr * f,
            clip_range=lambda f: clip * f,
            policy_kwargs=policy_kwargs,
        )
        return RecurrentPPO("MlpLstmPolicy", venv, **kwargs)

    model, times = sidebyside.train_sb3(build, steps, threads)
    return sidebyside.sb3_result(
        model, times, sb3_contrib_returns(model, seed), lstm_layers=lstm_layers(model.policy)
    )


# --------------------------------------------------------------------------- driver
def table(summary: dict[str, Any], runs: sidebyside.Runs) -> str:
    med = summary["median"]
    what = (
        f"Recurrent PPO (LSTM {HP['lstm_hidden_size']}, separate actor and critic LSTMs), {summary['env']} "
        "(CartPole-v1 without velocities)"
    )
    columns = [
        "library",
        "params",
        "wall time s (median)",
        "wall time per repeat",
        "steps/s (median)",
        "eval return (median)",
        "eval per repeat",
    ]
    rows = [
        [
            LABELS[lib],
            f"{runs[lib][0]['params']:,}",
            f"{med[lib]['train_s']:.2f}",
            sidebyside.per_repeat(runs[lib], "train_s", "{:.2f}"),
            f"{med[lib]['steps_per_s']:,.0f}",
            f"{med[lib]['eval_return']:.1f}",
            sidebyside.per_repeat(runs[lib], "eval_return", "{:.1f}"),
        ]
        for lib in LIBS
    ]
    wall = f"**{summary['ratio_wall_time']:.2f}×** (goal ≤ {GOAL_WALL_RATIO}×)"
    rows.append(
        ["**ratio advantage ÷ sb3-contrib**", "", wall, "", f"{summary['ratio_steps_per_s']:.2f}×", "", ""]
    )
    return sidebyside.printed_table(summary, what, columns, rows, EVAL_EPISODES, best=500)


def main(argv: list[str] | None = None) -> None:
    args = sidebyside.parse_args(__doc__, LIBS, 100_000, argv)
    if args.worker:
        sidebyside.work(run_advantage if args.worker == "advantage" else run_sb3_contrib, args)
        return

    steps = -(-args.steps // ROLLOUT) * ROLLOUT  # whole rollouts, the same number in both
    runs = sidebyside.run_repeats(__file__, LABELS, steps, args.repeats, args.threads)
    sidebyside.check_same_networks(runs, LABELS, "lstm_layers", "LSTMs")
    summary = sidebyside.summary(
        "recurrent-ppo-masked-cartpole",
        ENV,
        PACKAGES,
        HP,
        runs,
        args,
        median_keys=("train_s", "steps_per_s", "eval_return"),
        ratios={"ratio_wall_time": "train_s", "ratio_steps_per_s": "steps_per_s"},
        rounded_steps=steps,
        goal_ratio_wall_time=GOAL_WALL_RATIO,
    )
    sidebyside.report(table(summary, runs), summary, args.json)


if __name__ == "__main__":
    main()
