"""Deep Q-learning (DQN; Mnih et al. 2015, Nature 518, "Human-level control through deep RL").

"Stochastic gradient descent + exploration + experience replay + fixed Q-targets"
("Intro to RL Part I", deep Q-learning). Minimize over the online weights w

    L(w) = E_{(s,a,r,s')~D} [ ℓ( r + γ (1 − terminated) max_a' Q(s', a'; w⁻) − Q(s, a; w) ) ]

with ℓ the Huber loss (or squared error), D a replay buffer of past transitions and w⁻
the fixed target weights, copied from w every C steps (or moved toward them by Polyak
averaging, w⁻ ← τ w + (1 − τ) w⁻). Double DQN (van Hasselt et al. 2016, eq. 4) picks the
next action with the online network and values it with the target one:
y = r + γ (1 − terminated) Q(s', argmax_a' Q(s', a'; w); w⁻). Pseudocode::

    for step = 1, 2, ...
        a ← uniform if step ≤ learning_starts else ε-greedy(Q(s, ·; w))     # ACT
        s', r ← env(a); store (s, a, r, s', terminated, truncated) in D      # the real final s'
        every target_update_interval steps: w⁻ ← τ w + (1 − τ) w⁻            # FIXED TARGETS
        every train_freq steps, gradient_steps times:                        # REPLAY + SGD
            minibatch from D; y ← r + γ (1 − terminated) max_a' Q(s', a'; w⁻)
            w ← w − lr ∇_w mean ℓ(y − Q(s, a; w))

A time limit (truncation) bootstraps from the stored final observation; only a true
termination cuts the return. The step counters (``train_freq``, ``target_update_interval``,
``learning_starts``, the ε schedule) count environment transitions, summed over the
parallel envs, like ``total_steps``. Checkpoints hold the weights, target, Adam state,
RNGs and env state; with ``save_replay`` also the replay buffer, and a resume is exact.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from advantage.core.losses import td_loss
from advantage.core.optim import FlatOptimizer, flat_parameters
from advantage.core.replay import ReplayBuffer
from advantage.envs.make import env_factory
from advantage.envs.vec import EpisodeStats, VecEnv
from advantage.errors import ResumeWarning, TrainingError, UsageError
from advantage.nets.device import configure_torch, resolve_device
from advantage.nets.mlp import MLP
from advantage.run.checkpoint import restore_rng, rng_state
from advantage.run.config import RunConfig, hp
from advantage.run.run import Run

ALGO = "dqn"


@dataclass
class DQNConfig(RunConfig):
    """DQN hyperparameters. Defaults are Stable-Baselines3's, except the 100k buffer."""

    num_envs: int = hp(1, "parallel envs; each of their steps adds one transition")
    buffer_size: int = hp(100_000, "replay capacity in transitions (checked against free memory)")
    learning_starts: int = hp(100, "uniformly random actions, and no training, for this many steps")
    batch_size: int = hp(32, "transitions per gradient step")
    learning_rate: float = hp(1e-4, "Adam step size")
    optim_eps: float = hp(1e-8, "Adam's ε")
    gamma: float = hp(0.99, "γ: discount")
    train_freq: int = hp(4, "env steps between training phases")
    gradient_steps: int = hp(1, "gradient steps in each training phase")
    target_update_interval: int = hp(10_000, "C: env steps between target updates")
    tau: float = hp(1.0, "target update w⁻ ← τ w + (1 − τ) w⁻; 1 copies (hard update)")
    epsilon_start: float = hp(1.0, "ε of ε-greedy at the start")
    epsilon_final: float = hp(0.05, "ε after the decay (also used by stochastic evaluation)")
    exploration_fraction: float = hp(0.1, "fraction of the run over which ε decays linearly")
    loss: str = hp("huber", "huber (δ = 1, Mnih et al. 2015) | mse")
    double_dqn: bool = hp(False, "Double DQN targets: argmax by the online net, value by the target")
    max_grad_norm: float = hp(10.0, "clip the global gradient norm to this")
    hidden_sizes: tuple[int, ...] = hp((64, 64), "hidden layer widths of the Q-network")
    activation: str = hp("relu", "tanh | relu")
    ortho_init: bool = hp(False, "orthogonal init (gain √2, head 1) instead of nn.Linear's uniform")
    save_replay: bool = hp(False, "put the replay buffer in checkpoints, for an exact resume")
    log_every: int = hp(1000, "environment steps between progress.csv rows")

    def __post_init__(self) -> None:
        self.require_positive(
            "total_steps", "num_envs", "buffer_size", "batch_size", "learning_rate", "train_freq"
        )
        self.require_positive("gradient_steps", "target_update_interval", "log_every")
        if self.learning_starts < 0:
            raise UsageError(f"learning_starts must be 0 or more, got {self.learning_starts}")
        for name in ("gamma", "epsilon_start", "epsilon_final", "exploration_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise UsageError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if not 0 < self.tau <= 1:
            raise UsageError(f"tau must lie in (0, 1], got {self.tau}")
        if self.loss not in ("huber", "mse"):
            raise UsageError(f"loss must be huber or mse, got '{self.loss}'")
        if self.activation not in ("tanh", "relu"):
            raise UsageError(f"activation must be tanh or relu, got '{self.activation}'")


# ---------------------------------------------------------------------------- the agent
@dataclass
class QAgent:
    """A Q-network over Box observations and Discrete actions; acts greedily (or ε-greedily)."""

    net: MLP
    obs_shape: tuple[int, ...]
    num_actions: int
    epsilon: float  # of stochastic predictions
    device: torch.device

    def q_values(self, obs: np.ndarray) -> Tensor:
        x = torch.as_tensor(np.asarray(obs), device=self.device).float()
        return self.net.tower(0, x)

    @torch.inference_mode()
    def predict(self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None):
        """Greedy actions for a batch ``[B, *obs_shape]`` or one observation; ``deterministic=False``
        takes a uniformly random action with probability ``epsilon`` instead."""
        obs = np.asarray(obs)
        single = obs.shape == self.obs_shape
        batch = obs[None] if single else obs
        actions = self.q_values(batch).argmax(1)
        if not deterministic:
            explore = torch.rand(len(batch), generator=generator, device=self.device) < self.epsilon
            random = torch.randint(self.num_actions, (len(batch),), generator=generator, device=self.device)
            actions = torch.where(explore, random, actions)
        out = actions.cpu().numpy()
        return out[0] if single else out


def build_agent(cfg: DQNConfig, observation_space: gym.Space, action_space: gym.Space) -> QAgent:
    if not isinstance(action_space, gym.spaces.Discrete):
        raise UsageError(
            f"dqn needs Discrete actions; {cfg.env} has {action_space}. "
            "For continuous actions use a policy-gradient method such as ppo"
        )
    if not isinstance(observation_space, gym.spaces.Box):
        hint = (
            " (tabular q-learning handles Discrete states)"
            if isinstance(observation_space, gym.spaces.Discrete)
            else ""
        )
        raise UsageError(f"dqn needs Box observations; {cfg.env} has {observation_space}{hint}")
    torch.manual_seed(cfg.seed)
    obs_dim = int(np.prod(observation_space.shape))
    net = MLP([obs_dim, *cfg.hidden_sizes, int(action_space.n)], activation=cfg.activation)
    if cfg.ortho_init:
        net.init_orthogonal(np.sqrt(2), (1.0,))
    device = resolve_device(cfg.device, sum(p.numel() for p in net.parameters()))
    net.to(device)
    return QAgent(net, tuple(observation_space.shape), int(action_space.n), cfg.epsilon_final, device)


# ------------------------------------------------------------------------- the learner
@dataclass
class DQNLearner:
    """What a DQN run carries: online and target networks, Adam, replay, envs, RNGs, counters."""

    cfg: DQNConfig
    agent: QAgent
    target: MLP
    target_params: Tensor  # the target network's weights as one flat buffer
    optim: FlatOptimizer
    replay: ReplayBuffer
    envs: VecEnv
    obs: np.ndarray
    rng: np.random.Generator  # exploration and minibatch sampling
    generator: torch.Generator
    step: int = 0
    iteration: int = 0
    updates: int = 0  # gradient steps taken


def build(cfg: DQNConfig) -> DQNLearner:
    """Envs, networks, optimizer and the preallocated replay buffer; bad input raises UsageError."""
    configure_torch(cfg.torch_threads)
    make = env_factory(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)
    envs = VecEnv(make, cfg.num_envs, cfg.seed)
    try:
        agent = build_agent(cfg, envs.single_observation_space, envs.single_action_space)
        obs_space = envs.single_observation_space
        replay = ReplayBuffer(cfg.buffer_size, obs_space.shape, obs_space.dtype, (), np.int64, agent.device)
    except UsageError:
        envs.close()
        raise
    optim = FlatOptimizer(agent.net, cfg.learning_rate, eps=cfg.optim_eps)
    target = MLP(
        [agent.net.weights[0].shape[1], *cfg.hidden_sizes, agent.num_actions], activation=cfg.activation
    )
    target.to(agent.device).requires_grad_(False)
    target_params = flat_parameters(target)
    target_params.copy_(optim.params)
    generator = torch.Generator(device=agent.device).manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    return DQNLearner(cfg, agent, target, target_params, optim, replay, envs, envs.reset(), rng, generator)


def epsilon(cfg: DQNConfig, step: int) -> float:
    """ε at ``step``: linear from ``epsilon_start`` to ``epsilon_final``, then constant."""
    progress = min(1.0, step / max(1.0, cfg.exploration_fraction * cfg.total_steps))
    return cfg.epsilon_start + progress * (cfg.epsilon_final - cfg.epsilon_start)


def q_targets(
    rewards: Tensor,
    terminated: Tensor,
    q_next_target: Tensor,
    gamma: float,
    q_next_online: Tensor | None = None,
) -> Tensor:
    """y = r + γ (1 − terminated) max_a' Q⁻(s', a'); with ``q_next_online``, Double DQN's
    y = r + γ (1 − terminated) Q⁻(s', argmax_a' Q(s', a')). Q tables are ``[B, A]``."""
    if q_next_online is None:
        next_value = q_next_target.max(1).values
    else:
        next_value = q_next_target.gather(1, q_next_online.argmax(1, keepdim=True)).squeeze(1)
    return rewards + gamma * (1.0 - terminated) * next_value


def soft_update(target: Tensor, online: Tensor, tau: float) -> None:
    """w⁻ ← τ w + (1 − τ) w⁻ (Lillicrap et al. 2015); τ = 1 is the hard copy of Mnih et al. 2015."""
    if tau == 1.0:
        target.copy_(online)
    else:
        target.lerp_(online, tau)


def warmup(cfg: DQNConfig) -> int:
    """Transitions the buffer must hold before training, also after a resume that did not restore it."""
    return max(cfg.batch_size, min(cfg.learning_starts, cfg.buffer_size))


def crossed(step: int, n: int, every: int) -> bool:
    """Whether the last ``n`` steps, ending at ``step``, passed a multiple of ``every``."""
    return step // every != (step - n) // every


def act(learner: DQNLearner) -> tuple[np.ndarray, EpisodeStats]:
    """ACT and store: one step of every env; returns the actions and the finished episodes."""
    cfg, agent, rng, n = learner.cfg, learner.agent, learner.rng, learner.cfg.num_envs
    obs = learner.obs
    random_actions = rng.integers(0, agent.num_actions, n)
    if learner.step < cfg.learning_starts:
        actions = random_actions
    else:
        explore = rng.random(n) < epsilon(cfg, learner.step)
        actions = random_actions
        if not explore.all():
            with torch.inference_mode():
                greedy = agent.q_values(obs).argmax(1).cpu().numpy()
            actions = np.where(explore, random_actions, greedy)
    next_obs, rewards, terminated, truncated, final_obs, episodes = learner.envs.step(actions)
    real_next = next_obs
    if final_obs is not None:  # the row of an ended episode holds its true last observation
        real_next = np.where((terminated | truncated).reshape(-1, *[1] * (obs.ndim - 1)), final_obs, next_obs)
    learner.replay.add(obs, actions, rewards, real_next, terminated, truncated)
    learner.obs = next_obs
    learner.step += n
    return actions, episodes


@torch.no_grad()
def gradient_step(learner: DQNLearner) -> tuple[Tensor, Tensor]:
    """One SGD step on a replayed minibatch; returns (loss, mean Q(s, a)) as 0-d tensors."""
    cfg, net, optim = learner.cfg, learner.agent.net, learner.optim
    batch = learner.replay.sample(cfg.batch_size, learner.rng)
    next_obs = batch.next_obs.float()
    q_next_online = net.tower(0, next_obs) if cfg.double_dqn else None
    y = q_targets(
        batch.rewards, batch.terminated, learner.target.tower(0, next_obs), cfg.gamma, q_next_online
    )
    q_all, inputs = net.forward_keep(batch.obs.float())
    a = batch.actions.unsqueeze(1)
    q = q_all[0].gather(1, a).squeeze(1)
    loss, d_q = td_loss(q, y, cfg.loss)
    d_out = torch.zeros_like(q_all).scatter_(2, a.unsqueeze(0), d_q.reshape(1, -1, 1))
    optim.zero_grad()
    net.backward(inputs, d_out)
    optim.clip_grad_norm(cfg.max_grad_norm)
    optim.step()
    learner.updates += 1
    return loss, q.mean()


def train(cfg: DQNConfig, run: Run | None = None, learner: DQNLearner | None = None) -> DQNLearner:
    """Train as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build(cfg)
    run = run or Run.silent()
    n = cfg.num_envs
    with run.progress(learner.step, cfg.total_steps):
        while learner.step < cfg.total_steps and not run.stop_requested:
            learner.iteration += 1
            finished = EpisodeStats()
            loss_sum, q_sum, updates = torch.zeros(()), torch.zeros(()), 0
            for _ in range(max(1, cfg.log_every // n)):
                if learner.step >= cfg.total_steps:
                    break
                _, episodes = act(learner)
                finished.returns += episodes.returns
                finished.lengths += episodes.lengths
                step = learner.step
                if crossed(step, n, cfg.target_update_interval):
                    soft_update(learner.target_params, learner.optim.params, cfg.tau)
                if (
                    step > cfg.learning_starts
                    and learner.replay.size >= warmup(cfg)
                    and crossed(step, n, cfg.train_freq)
                ):
                    for _ in range(cfg.gradient_steps):
                        loss, q = gradient_step(learner)
                        loss_sum += loss.cpu()
                        q_sum += q.cpu()
                        updates += 1
            stats = {"epsilon": epsilon(cfg, learner.step), "updates": float(learner.updates)}
            if updates:
                stats |= {"loss": float(loss_sum) / updates, "q_mean": float(q_sum) / updates}
                if not np.isfinite(stats["loss"]) or not torch.isfinite(learner.optim.params).all():
                    raise TrainingError(
                        f"non-finite loss at step {learner.step}; lower learning_rate or use loss=huber"
                    )
            run.log(learner.step, stats, finished)
            run.maybe_checkpoint(learner.step, lambda: checkpoint(learner))
    run.finish(learner.step, lambda: checkpoint(learner))
    return learner


# --------------------------------------------------------------------------- checkpoints
def checkpoint(learner: DQNLearner) -> tuple[dict[str, Tensor], dict[str, Any]]:
    tensors = {f"agent.{k}": v for k, v in learner.agent.net.state_dict().items()}
    tensors["target.params"] = learner.target_params
    tensors |= learner.optim.state_dict("optim")
    rng_tensors, rng_meta = rng_state(learner.generator)
    tensors |= rng_tensors
    replay_meta = None
    if learner.cfg.save_replay:
        replay_tensors, replay_meta = learner.replay.state_dict("replay")
        tensors |= replay_tensors
    meta = {
        "algo": ALGO,
        "config": dataclasses.asdict(learner.cfg),
        "step": learner.step,
        "iteration": learner.iteration,
        "updates": learner.updates,
        "env_state": learner.envs.state(),
        "rng": rng_meta,
        "explore_rng": learner.rng.bit_generator.state,
        "replay": replay_meta,
    }
    return tensors, meta


def _load_net(net: MLP, tensors: dict[str, Tensor]) -> None:
    own = {k[len("agent.") :]: v for k, v in tensors.items() if k.startswith("agent.")}
    with torch.no_grad():
        for name, param in net.state_dict().items():
            if name not in own or own[name].shape != param.shape:
                raise UsageError(
                    f"checkpoint does not match this Q-network at '{name}'; "
                    "load it with the config it was trained with"
                )
            param.copy_(own[name])


def restore(learner: DQNLearner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """Put a freshly built learner into the saved state; the replay buffer too if it was saved."""
    _load_net(learner.agent.net, tensors)
    learner.target_params.copy_(tensors["target.params"])
    learner.optim.load_state_dict(tensors, "optim")
    restore_rng(learner.generator, tensors, meta["rng"])
    learner.rng.bit_generator.state = meta["explore_rng"]
    learner.step, learner.iteration = int(meta["step"]), int(meta["iteration"])
    learner.updates = int(meta["updates"])
    learner.obs = learner.envs.restore(meta["env_state"])
    if meta.get("replay") is not None:
        learner.replay.load_state_dict(tensors, "replay", meta["replay"])
    else:
        warnings.warn(
            ResumeWarning(
                "this checkpoint has no replay buffer (train with --save-replay for an exact resume): "
                f"training goes on once {warmup(learner.cfg):,} new "
                "transitions are stored, and will not match an uninterrupted run"
            ),
            stacklevel=2,
        )


def load_agent(cfg: DQNConfig, tensors: dict[str, Tensor]) -> QAgent:
    env = env_factory(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)()
    try:
        agent = build_agent(cfg, env.observation_space, env.action_space)
    finally:
        env.close()
    _load_net(agent.net, tensors)
    return agent


Config = DQNConfig
