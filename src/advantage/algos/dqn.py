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

Neither w⁻ nor D changes during the gradient steps of one phase, so a phase draws all its
minibatches at once and computes their targets in a few large products
(:func:`training_phase`): the same distribution of minibatches and the same targets as
drawing them step by step, at a fraction of the per-step cost.

A time limit (truncation) bootstraps from the stored final observation; only a true
termination cuts the return. The step counters (``train_freq``, ``target_update_interval``,
``learning_starts``, the ε schedule) count environment transitions, summed over the
parallel envs, like ``total_steps``. Checkpoints hold the weights, target, Adam state,
RNGs and env state; with ``save_replay`` also the replay buffer, and a resume is exact.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from advantage.algos import offpolicy
from advantage.algos.offpolicy import (
    OFF_POLICY_NET,
    OffPolicyConfig,
    action_mask,
    checkpoint_common,
    crossed,
    random_actions,
    restore_common,
    soft_update,
    train_loop,
)
from advantage.core import losses, tree
from advantage.core.optim import FlatOptimizer, flat_parameters, gradient_step
from advantage.core.parts import hp, part, require_positive
from advantage.core.replay import FrameReplay, ReplayBatch, ReplayBuffer
from advantage.core.spaces import MASK_KEY, ObsLayout
from advantage.core.tree import Tree
from advantage.envs.atari import AtariVecEnv
from advantage.envs.make import env_maker, training_envs
from advantage.envs.vec import VecEnv, env_spaces
from advantage.errors import UsageError
from advantage.nets.device import configure_torch, resolve_device
from advantage.nets.part import NetPart
from advantage.nets.policy import QNetwork, build_front, masks_actions
from advantage.run.checkpoint import load_weights, seed_global_rngs
from advantage.run.run import Run

ALGO = "dqn"


@dataclass
class DQNConfig(OffPolicyConfig):
    """DQN hyperparameters. Defaults are Stable-Baselines3's, except the 100k buffer."""

    buffer_size: int = hp(100_000, "replay capacity in transitions (checked against free memory)")
    batch_size: int = hp(32, "transitions per gradient step")
    learning_rate: float = hp(1e-4, "Adam step size")
    optim_eps: float = hp(1e-8, "Adam's ε")
    train_freq: int = hp(4, "env steps between training phases")
    target_update_interval: int = hp(10_000, "C: env steps between target updates")
    tau: float = hp(1.0, "target update w⁻ ← τ w + (1 − τ) w⁻; 1 copies (hard update)")
    epsilon_start: float = hp(1.0, "ε of ε-greedy at the start")
    epsilon_final: float = hp(0.05, "ε after the decay (also used by stochastic evaluation)")
    exploration_fraction: float = hp(0.1, "fraction of the run over which ε decays linearly")
    loss: str = hp("huber", "huber (δ = 1, Mnih et al. 2015) | mse")
    double_dqn: bool = hp(False, "Double DQN targets: argmax by the online net, value by the target")
    max_grad_norm: float = hp(10.0, "clip the global gradient norm to this")
    net: NetPart = part(NetPart, **OFF_POLICY_NET | {"hidden_sizes": (64, 64)})

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "target_update_interval", "max_grad_norm")
        if self.augment != "none":
            raise UsageError("augment is for sac, td3 and ddpg on images; dqn takes its frames as they are")
        for name in ("epsilon_start", "epsilon_final", "exploration_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise UsageError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.loss not in ("huber", "mse"):
            raise UsageError(f"loss must be huber or mse, got '{self.loss}'")


# ---------------------------------------------------------------------------- the agent
@dataclass
class QAgent:
    """A Q-network and how observations reach it; acts greedily (or ε-greedily)."""

    net: QNetwork
    layout: ObsLayout
    num_actions: int
    epsilon: float  # of stochastic predictions
    device: torch.device

    def to_env(self, actions: np.ndarray) -> np.ndarray:
        return actions

    @property
    def masked(self) -> bool:
        return self.net.masked

    def q_values(self, obs: Tree) -> Tensor:
        """Q(s, ·) ``[B, A]`` for the vector env's observations (leaves ``[B, ...]``)."""
        # (.forward: nn.Module's call adds its hook checks to every single-observation act)
        return self.net.forward(tree.to_tensor(self.layout.stored(obs), self.device))

    @torch.inference_mode()
    def actions(self, obs: Tree, deterministic: bool = True, generator: torch.Generator | None = None):
        """Greedy actions for a batch as the vector env holds it (leaves ``[B, ...]``);
        ``deterministic=False`` takes a uniformly random action with probability ``epsilon`` instead."""
        actions = self.q_values(obs).argmax(1)
        if not deterministic:
            n = len(actions)
            explore = torch.rand(n, generator=generator, device=self.device) < self.epsilon
            if self.net.masked:  # uniform over the valid actions
                valid = torch.as_tensor(np.asarray(obs[MASK_KEY]), device=self.device).bool()
                draws = torch.rand(valid.shape, generator=generator, device=self.device)
                random = torch.where(valid, draws, -1.0).argmax(1)
            else:
                random = torch.randint(self.num_actions, (n,), generator=generator, device=self.device)
            actions = torch.where(explore, random, actions)
        return actions.cpu().numpy()

    def predict(self, obs: Any, deterministic: bool = True, generator: torch.Generator | None = None):
        """:meth:`actions` for one raw observation (as ``env.step`` returns it) or a batch of them."""
        batch, single = self.layout.batch(obs)
        out = self.actions(batch, deterministic, generator)
        return out[0] if single else out


def q_network(cfg: DQNConfig, layout: ObsLayout, num_actions: int, masked: bool = False) -> QNetwork:
    """Q(s, ·; w): the encoder ``cfg`` names, then the MLP, initialized from torch's global RNG;
    ``masked``: by the observations' action mask."""
    front = build_front(layout, cfg.net, towers=1, masked=masked)
    net = QNetwork(
        front, num_actions, tuple(cfg.net.hidden_sizes), cfg.net.activation, masked, cfg.net.layer_norm
    )
    if cfg.net.ortho_init:
        net.body.init_orthogonal(np.sqrt(2), (1.0,))
    return net


def build_agent(cfg: DQNConfig, observation_space: gym.Space, action_space: gym.Space) -> QAgent:
    if not isinstance(action_space, gym.spaces.Discrete):
        raise UsageError(
            f"dqn needs Discrete actions; {cfg.task.env} has {action_space}. "
            "For continuous actions use sac or ppo"
        )
    layout = ObsLayout(observation_space)
    masked = masks_actions(layout, cfg.task.action_mask, action_space, "dqn")
    torch.manual_seed(cfg.run.seed)
    net = q_network(cfg, layout, int(action_space.n), masked)
    device = resolve_device(cfg.run.device, net)
    net.to(device)
    return QAgent(net, layout, int(action_space.n), cfg.epsilon_final, device)


# ------------------------------------------------------------------------- the learner
@dataclass
class DQNLearner:
    """What a DQN run carries: online and target networks, Adam, replay, envs, RNGs, counters."""

    cfg: DQNConfig
    agent: QAgent
    target: QNetwork
    target_params: Tensor  # the target network's weights as one flat buffer
    optim: FlatOptimizer
    replay: ReplayBuffer | FrameReplay
    envs: VecEnv
    obs: Tree
    rng: np.random.Generator  # exploration and minibatch sampling
    generator: torch.Generator
    step: int = 0
    iteration: int = 0
    updates: int = 0  # gradient steps taken


def build(cfg: DQNConfig) -> DQNLearner:
    """Envs, networks, optimizer and the preallocated replay buffer; bad input raises UsageError."""
    configure_torch(cfg.run.torch_threads, cfg.run.matmul_precision)
    seed_global_rngs(cfg.run.seed)
    envs = training_envs(cfg.task, cfg.atari, cfg.num_envs, cfg.run.seed)
    try:
        agent = build_agent(cfg, envs.single_observation_space, envs.single_action_space)
        replay = replay_for(cfg, envs, agent)
    except UsageError:
        envs.close()
        raise
    optim = FlatOptimizer(agent.net, cfg.learning_rate, eps=cfg.optim_eps)
    target = q_network(cfg, agent.layout, agent.num_actions, agent.net.masked)
    target.to(agent.device).requires_grad_(False)
    target_params = flat_parameters(target)
    target_params.copy_(optim.params)
    generator = torch.Generator(device=agent.device).manual_seed(cfg.run.seed)
    rng = np.random.default_rng(cfg.run.seed)
    return DQNLearner(cfg, agent, target, target_params, optim, replay, envs, envs.reset(), rng, generator)


def replay_for(cfg: DQNConfig, envs: Any, agent: QAgent) -> ReplayBuffer | FrameReplay:
    """A FrameReplay for an Atari game's stacked frames (each frame stored once), else a ReplayBuffer."""
    if isinstance(envs, AtariVecEnv):
        game = envs.game
        every = -(-game.max_frames // game.frame_skip)  # the fewest steps a time limit can cut after
        return FrameReplay(cfg.buffer_size, agent.layout, game.frame_stack, cfg.num_envs, every, agent.device)
    return ReplayBuffer(cfg.buffer_size, agent.layout, (), np.int64, agent.device)


def epsilon(cfg: DQNConfig, step: int) -> float:
    """ε at ``step``: linear from ``epsilon_start`` to ``epsilon_final``, then constant."""
    progress = min(1.0, step / max(1.0, cfg.exploration_fraction * cfg.run.total_steps))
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
        next_value = q_next_target.amax(1)
    else:
        next_value = q_next_target.gather(1, q_next_online.argmax(1, keepdim=True)).squeeze(1)
    return torch.addcmul(rewards, 1.0 - terminated, next_value, value=gamma)


def explore(learner: DQNLearner, obs: np.ndarray) -> np.ndarray:
    """ε-greedy: a uniformly random action with probability ε, else argmax_a Q(s, a)."""
    cfg, agent, rng, n = learner.cfg, learner.agent, learner.rng, learner.cfg.num_envs
    explore = rng.random(n) < epsilon(cfg, learner.step)
    space, mask = learner.envs.single_action_space, action_mask(learner, obs)
    if explore.all():
        return random_actions(space, n, rng, mask)
    actions = agent.actions(obs)
    if explore.any():  # (the random actions are drawn only when needed: a draw costs an act's time)
        valid = None if mask is None else np.asarray(mask)[explore]
        actions[explore] = random_actions(space, int(explore.sum()), rng, valid)
    return actions


# A phase's draw is cut so that its observations (and next observations) take at most
# PHASE_BYTES, and the target network runs on at most TARGET_ROWS rows at a time: larger
# products fall out of the CPU's caches and run slower per row.
PHASE_BYTES = 32 << 20
TARGET_ROWS = 2048


def training_phase(learner: DQNLearner, steps: int) -> Iterator[dict[str, Tensor]]:
    """``steps`` gradient steps, yielding each one's loss and mean Q(s, a).

    The minibatches are drawn together, ``steps × batch_size`` transitions uniformly with
    replacement (in pieces of at most PHASE_BYTES of observations), and Q(s', ·; w⁻) of all of
    them is computed before the first step: the target network is fixed for the phase.
    """
    cfg, replay, b = learner.cfg, learner.replay, learner.cfg.batch_size
    per_draw = max(1, min(steps, PHASE_BYTES // (2 * b * max(1, replay.obs_bytes))))
    for first in range(0, steps, per_draw):
        n = min(per_draw, steps - first)
        drawn = replay.sample(n * b, learner.rng)
        with torch.no_grad():
            q_next = torch.cat([
                learner.target(tree.index(drawn.next_obs, slice(i, i + TARGET_ROWS)))
                for i in range(0, n * b, TARGET_ROWS)
            ])  # fmt: skip
            if not cfg.double_dqn:
                y = q_targets(drawn.rewards, drawn.terminated, q_next, cfg.gamma)
        for g in range(n):
            rows = slice(g * b, (g + 1) * b)
            batch = drawn.rows(rows)
            if cfg.double_dqn:  # the argmax by the online network, which moves every step
                with torch.no_grad():
                    online = learner.agent.net(batch.next_obs)
                y_g = q_targets(batch.rewards, batch.terminated, q_next[rows], cfg.gamma, online)
            else:
                y_g = y[rows]
            terms = loss(learner.agent.net, batch, y_g, cfg)
            gradient_step(learner.optim, terms["loss"], cfg.max_grad_norm)  # REPLAY + SGD
            yield {"loss": terms["loss"].detach(), "q_mean": terms["q_mean"]}


def loss(net: QNetwork, batch: ReplayBatch, y: Tensor, cfg: DQNConfig) -> dict[str, Tensor]:
    """L(w) = mean ℓ(y − Q(s, a; w)) on the minibatch toward its fixed targets ``y`` (ℓ: Huber or
    squared error); also the mean Q(s, a), for the log."""
    q = net(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    return {"loss": losses.td_loss(q, y, cfg.loss), "q_mean": q.detach().mean()}


def train(cfg: DQNConfig, run: Run | None = None, learner: DQNLearner | None = None) -> DQNLearner:
    """Train as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build(cfg)

    def target_copy() -> None:  # FIXED TARGETS: every C env steps
        if crossed(learner.step, cfg.num_envs, cfg.target_update_interval):
            soft_update(learner.target_params, learner.optim.params, cfg.tau)

    train_loop(
        learner,
        run or Run.silent(),
        lambda obs: explore(learner, obs),
        lambda steps: training_phase(learner, steps),
        lambda: checkpoint(learner),
        after_step=target_copy,
        extra_stats=lambda: {"epsilon": epsilon(cfg, learner.step)},
    )
    return learner


# --------------------------------------------------------------------------- checkpoints
def checkpoint(learner: DQNLearner) -> tuple[dict[str, Tensor], dict[str, Any]]:
    tensors = {f"agent.{k}": v for k, v in learner.agent.net.state_dict().items()}
    tensors |= learner.agent.layout.state_dict("observations")
    tensors["target.params"] = learner.target_params
    tensors |= learner.optim.state_dict("optim")
    return checkpoint_common(learner, ALGO, tensors)


def restore(learner: DQNLearner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """Put a freshly built learner into the saved state; the replay buffer too if it was saved."""
    learner.agent.layout.check_state_dict(tensors, "observations")
    load_weights(learner.agent.net, tensors, "agent")
    learner.target_params.copy_(tensors["target.params"])
    learner.optim.load_state_dict(tensors, "optim")
    restore_common(learner, tensors, meta)


def load_agent(cfg: DQNConfig, tensors: dict[str, Tensor]) -> QAgent:
    observation_space, action_space = env_spaces(env_maker(cfg.task, cfg.atari))
    agent = build_agent(cfg, observation_space, action_space)
    agent.layout.check_state_dict(tensors, "observations")
    load_weights(agent.net, tensors, "agent")
    return agent


Config = DQNConfig
META = offpolicy.META
