"""What the on-policy actor-critic methods share: the agent's parts, built and saved alike.

:class:`Agent` bundles the policy network with the observation normalizer and the
action-space plumbing; it is what a checkpoint restores for evaluation and what
``predict`` runs. :class:`Learner` adds what training needs on top (envs, optimizer,
generator, counters). These are containers; the algorithms are functions over them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from advantage.core import losses, tree
from advantage.core.normalize import ObsNormalizer, RewardScaler
from advantage.core.optim import FlatOptimizer
from advantage.core.returns import explained_variance, gae
from advantage.core.rollout import Carry, Rollout, collect
from advantage.core.tree import Tree
from advantage.envs.make import env_maker
from advantage.envs.spaces import ObsLayout
from advantage.envs.vec import EpisodeStats, VecEnv, env_spaces, vector_env
from advantage.errors import TrainingError, UsageError
from advantage.nets import encoders
from advantage.nets.device import configure_torch, resolve_device
from advantage.nets.distributions import distribution_for
from advantage.nets.memory import MEMORY_HELP, MEMORY_KINDS, SIZE_HELP, Recurrence
from advantage.nets.policy import ActorCritic, build_front
from advantage.run.checkpoint import load_weights, restore_rng, rng_state, seed_global_rngs
from advantage.run.config import RunConfig, hp
from advantage.run.run import Run
from advantage.run.schema import TORCH_RNG, mapping, real, training_meta


@dataclass
class ActorCriticConfig(RunConfig):
    """The agent's fields every on-policy algorithm's config has: network and normalization."""

    hidden_sizes: tuple[int, ...] = hp((64, 64), "hidden layer widths of the actor and of the critic")
    activation: str = hp("tanh", "tanh | relu")
    ortho_init: bool = hp(True, "orthogonal init, gains √2 hidden, 0.01 policy head, 1 value head")
    log_std_init: float = hp(0.0, "initial log σ of the Gaussian policy (Box actions)")
    encoder: str = hp("auto", encoders.ENCODER_HELP)
    share_encoder: bool = hp(True, encoders.SHARE_HELP)
    discrete_embedding: int = hp(0, encoders.EMBEDDING_HELP)
    text_hidden: int = hp(64, encoders.TEXT_HELP)
    memory: str = hp("none", MEMORY_HELP)
    memory_size: int = hp(128, SIZE_HELP)
    seq_len: int = hp(0, "with memory: train on sequences of this many steps (0: whole rollouts)")
    norm_obs: bool = hp(
        False, "normalize float-vector observations by running mean/std (saved in checkpoints)"
    )
    norm_reward: bool = hp(False, "scale rewards by the running std of the discounted return")

    def __post_init__(self) -> None:
        super().__post_init__()
        self.check_network()
        encoders.check_fields(self)
        if self.memory not in MEMORY_KINDS:
            raise UsageError(f"memory must be one of {', '.join(MEMORY_KINDS)}, got '{self.memory}'")
        if not 1 <= self.memory_size <= encoders.MAX_WIDTH:
            raise UsageError(
                f"memory_size must be a width from 1 to {encoders.MAX_WIDTH}, got {self.memory_size}"
            )
        steps = getattr(self, "num_steps", None)
        if self.seq_len < 0 or (steps is not None and self.seq_len and steps % self.seq_len):
            raise UsageError(
                f"seq_len must divide num_steps ({steps}) into whole sequences (0: one per rollout), "
                f"got {self.seq_len}"
            )


@dataclass
class Agent:
    """Policy network + observation normalizer + how observations and actions reach it."""

    net: ActorCritic
    obs_norm: ObsNormalizer | None
    layout: ObsLayout
    action_space: gym.Space
    device: torch.device
    carry: Carry | None = None  # a recurrent agent's memory between calls of ``actions``

    def prepare(self, obs: Tree, update: bool = False) -> Tree:
        """The vector env's observations → what the rollout stores and the network reads (NumPy):
        normalized (``update``: after folding them into the statistics), in storage dtypes."""
        if self.obs_norm is not None:
            obs = self.obs_norm(obs, update)
        return self.layout.stored(obs)

    def observe(self, obs: Tree) -> Tree:
        """The vector env's observations → the network's input tensors (frozen statistics)."""
        return tree.to_tensor(self.prepare(obs), self.device)

    def to_env(self, actions: Tensor) -> np.ndarray:
        """Sampled actions → what the env takes: Box actions clipped to the bounds."""
        a = actions.cpu().numpy()
        if isinstance(self.action_space, gym.spaces.Box):
            return np.clip(a, self.action_space.low, self.action_space.high)
        return a

    @property
    def recurrent(self) -> bool:
        return self.net.recurrent

    @torch.inference_mode()
    def actions(
        self,
        obs: Tree,
        deterministic: bool = True,
        generator: torch.Generator | None = None,
        episode_start: Any = None,
    ) -> np.ndarray:
        """Env actions for a batch of observations as the vector env holds them (leaves ``[B, ...]``).

        A recurrent agent carries its memory from call to call (a new batch size starts afresh);
        ``episode_start`` (one bool per observation) marks the observations that begin an episode.
        """
        x = self.observe(obs)
        if not self.net.recurrent:
            actions, _, _, _ = self.net.act(x, generator, deterministic)
            return self.to_env(actions)
        n = tree.leading(x)
        if self.carry is None or len(self.carry.starts) != n:
            self.carry = Carry(self.net.initial_state(n), np.ones(n, dtype=bool))
        elif episode_start is not None:
            self.carry.starts = np.asarray(episode_start, dtype=bool).reshape(n).copy()
        (actions, _, _, _), _ = self.carry.step(
            lambda o, rec: self.net.act(o, generator, deterministic, rec), x, self.device
        )
        self.carry.starts = np.zeros(n, dtype=bool)
        return self.to_env(actions)

    def predict(
        self,
        obs: Any,
        deterministic: bool = True,
        generator: torch.Generator | None = None,
        episode_start: Any = None,
    ):
        """Env actions for one raw observation (as ``env.step`` returns it) or a batch of them; a
        recurrent agent carries its memory across calls (see :meth:`actions`)."""
        batch, single = self.layout.batch(obs)
        out = self.actions(batch, deterministic, generator, episode_start)
        return out[0] if single else out

    def state_dict(self) -> dict[str, Tensor]:
        tensors = {f"agent.{k}": v for k, v in self.net.state_dict().items()}
        tensors |= self.layout.state_dict("observations")
        if self.obs_norm is not None:
            tensors |= self.obs_norm.state_dict("obs_norm")
        return tensors

    def load_state_dict(self, tensors: dict[str, Tensor]) -> None:
        self.layout.check_state_dict(tensors, "observations")
        load_weights(self.net, tensors, "agent")
        if self.obs_norm is not None:
            self.obs_norm.load_state_dict(tensors, "obs_norm")


def build_agent(cfg: Any, algo: str, observation_space: gym.Space, action_space: gym.Space) -> Agent:
    """The agent for ``cfg`` with freshly initialized weights (seeded by ``cfg.seed``)."""
    layout = ObsLayout(observation_space)
    dist = distribution_for(action_space, algo, getattr(cfg, "log_std_init", 0.0))
    torch.manual_seed(cfg.seed)
    front = build_front(layout, cfg, towers=2)
    net = ActorCritic(front, dist, tuple(cfg.hidden_sizes), cfg.activation, cfg.ortho_init)
    device = resolve_device(cfg.device, net)
    net.to(device)
    obs_norm = ObsNormalizer(layout) if cfg.norm_obs else None
    return Agent(net, obs_norm, layout, action_space, device)


@dataclass
class Learner:
    """Everything a training run carries from one iteration to the next."""

    cfg: Any
    agent: Agent
    optim: FlatOptimizer
    envs: VecEnv
    obs: Tree  # the vector env's observations to continue from
    reward_scale: RewardScaler | None
    generator: torch.Generator
    rollout: Rollout | None = None  # the T × N storage each iteration refills
    carry: Carry | None = None  # a recurrent policy's state between steps (and iterations)
    step: int = 0
    iteration: int = 0
    extra: dict = dataclasses.field(default_factory=dict)  # algorithm-specific scalars (e.g. KL β)


def build_learner(cfg: Any, algo: str) -> Learner:
    """Envs, agent, optimizer and generator for a fresh run; bad input raises UsageError."""
    configure_torch(cfg.torch_threads, cfg.matmul_precision)
    seed_global_rngs(cfg.seed)
    envs = vector_env(env_maker(cfg), cfg.num_envs, cfg.seed)
    try:
        agent = build_agent(cfg, algo, envs.single_observation_space, envs.single_action_space)
        rollout = new_rollout(cfg, agent) if hasattr(cfg, "num_steps") else None  # REINFORCE: episodes
    except UsageError:
        envs.close()
        raise
    optim = FlatOptimizer(agent.net, cfg.learning_rate, **cfg.optimizer_kwargs)
    generator = torch.Generator(device=agent.device).manual_seed(cfg.seed)
    obs = envs.reset()
    if agent.obs_norm is not None:
        agent.obs_norm.update(obs)
    reward_scale = RewardScaler(cfg.num_envs, cfg.gamma) if cfg.norm_reward else None
    carry = None
    if agent.net.recurrent:  # every env starts an episode at its first step
        carry = Carry(agent.net.initial_state(cfg.num_envs), np.ones(cfg.num_envs, dtype=bool))
    return Learner(cfg, agent, optim, envs, obs, reward_scale, generator, rollout, carry)


def learner_checkpoint(learner: Learner, algo: str) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """(tensors, meta) of the whole training state, for an exact resume."""
    tensors = learner.agent.state_dict() | learner.optim.state_dict("optim")
    if learner.reward_scale is not None:
        tensors |= learner.reward_scale.state_dict("reward_scale")
    if learner.carry is not None:
        tensors["carry.state"] = learner.carry.state
        tensors["carry.starts"] = torch.from_numpy(learner.carry.starts.copy())
    rng_tensors, rng_meta = rng_state(learner.generator)
    tensors |= rng_tensors
    meta = {
        "algo": algo,
        "config": dataclasses.asdict(learner.cfg),
        "step": learner.step,
        "iteration": learner.iteration,
        "extra": learner.extra,
        "env_state": learner.envs.state(),
        "rng": rng_meta,
    }
    return tensors, meta


META = training_meta(extra=mapping(real), rng=TORCH_RNG)  # the schema of learner_checkpoint's meta


def restore_learner(learner: Learner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """Put a freshly built learner into the saved state (weights, optimizer, RNGs, envs)."""
    learner.agent.load_state_dict(tensors)
    learner.optim.load_state_dict(tensors, "optim")
    if learner.reward_scale is not None:
        learner.reward_scale.load_state_dict(tensors, "reward_scale")
    if learner.carry is not None:
        learner.carry.state.copy_(tensors["carry.state"])
        learner.carry.starts = tensors["carry.starts"].numpy().copy()
    restore_rng(learner.generator, tensors, meta["rng"])
    learner.step = int(meta["step"])
    learner.iteration = int(meta["iteration"])
    learner.extra = dict(meta["extra"])
    learner.obs = learner.envs.restore(meta["env_state"])


def load_agent(cfg: Any, tensors: dict[str, Tensor], algo: str) -> Agent:
    """The trained agent of a checkpoint, for evaluation and prediction (no optimizer, no envs)."""
    observation_space, action_space = env_spaces(env_maker(cfg))
    agent = build_agent(cfg, algo, observation_space, action_space)
    agent.load_state_dict(tensors)
    agent.net.eval()
    return agent


# ---------------------------------------------------------------------------------------
# The steps of one on-policy iteration, shared by the algorithms' train() loops.


def new_rollout(cfg: Any, agent: Agent) -> Rollout:
    dist = agent.net.dist
    return Rollout.empty(
        cfg.num_steps,
        cfg.num_envs,
        agent.layout,
        dist.action_shape,
        dist.action_dtype,
        dist.param_dim,
        agent.net.front.memory.state_shape if agent.net.recurrent else None,
    )


def start_iteration(learner: Learner) -> float:
    """Count the iteration; returns the fraction of the run still ahead (1 → 1/iterations)."""
    learner.iteration += 1
    iterations = math.ceil(learner.cfg.total_steps / (learner.cfg.num_envs * learner.cfg.num_steps))
    return 1.0 - (learner.iteration - 1) / iterations


def collect_rollout(learner: Learner, rollout: Rollout) -> EpisodeStats:
    """COLLECT: fill ``rollout`` with the current policy, without autograd bookkeeping."""
    agent = learner.agent
    with torch.inference_mode():
        learner.obs, episodes = collect(
            learner.envs,
            lambda obs, recurrence=None: agent.net.act(obs, learner.generator, recurrence=recurrence),
            agent.net.value,
            rollout,
            learner.obs,
            agent.to_env,
            agent.prepare,
            learner.reward_scale,
            agent.device,
            learner.carry,
        )
    learner.step += rollout.num_steps * rollout.num_envs
    return episodes


@torch.no_grad()
def estimate_advantages(rollout: Rollout, cfg: Any) -> tuple[Tensor, Tensor]:
    """ADVANTAGE: GAE(γ, λ) advantages and TD(λ) returns; truncation bootstrapped, termination not."""
    return gae(
        rollout.rewards,
        rollout.values,
        rollout.next_values,
        rollout.terminated,
        rollout.truncated,
        cfg.gamma,
        cfg.gae_lambda,
    )


def end_iteration(
    learner: Learner,
    run: Run,
    algo: str,
    stats: dict[str, float],
    episodes: EpisodeStats,
    rollout: Rollout,
    returns: Tensor,
) -> None:
    """Stop on a non-finite loss (before it reaches a checkpoint), log, checkpoint."""
    if not all(math.isfinite(v) for v in stats.values()):
        raise TrainingError(
            f"non-finite loss at iteration {learner.iteration} (step {learner.step}); "
            "lower learning_rate or turn on norm_obs / norm_reward"
        )
    stats["explained_variance"] = explained_variance(rollout.values.flatten(), returns.flatten())
    run.log(learner.step, stats, episodes)
    run.maybe_checkpoint(learner.step, lambda: learner_checkpoint(learner, algo))


@dataclass
class Batch:
    """A rollout's transitions with the old policy's numbers and the targets, on the update's device.

    Feed-forward policies: every field is flat ``[B, ...]`` (time and env in one axis) and a
    minibatch is any set of rows. Recurrent ones: the rollout is cut into sequences of ``seq_len``
    steps, ``[L, S]`` with S = (T / L) · N; ``obs`` leaves stay ``[L, S, ...]``, the other fields
    are flat ``[L·S, ...]`` in time-major order (row l·S + s), ``recurrence`` holds each sequence's
    stored initial state and its episode starts, and a minibatch is a set of whole sequences.
    """

    obs: Tree
    actions: Tensor
    log_prob_old: Tensor
    values_old: Tensor
    params_old: Tensor
    advantages: Tensor
    returns: Tensor
    recurrence: Recurrence | None = None

    @classmethod
    def of(
        cls, rollout: Rollout, advantages: Tensor, returns: Tensor, device: torch.device, seq_len: int = 0
    ) -> Batch:
        """The rollout laid out for the update, on the device the update runs on."""
        t, n = rollout.num_steps, rollout.num_envs
        if rollout.states is None:

            def flat(x: Tensor) -> Tensor:
                return x.reshape(t * n, *x.shape[2:]).to(device)

            obs, recurrence = tree.tree_map(flat, rollout.obs), None
        else:
            length = seq_len or t
            chunks = t // length

            def sequences(x: Tensor) -> Tensor:  # [T, N, ...] → [L, C·N, ...]
                rest = x.shape[2:]
                x = x.reshape(chunks, length, n, *rest).transpose(0, 1)
                return x.reshape(length, chunks * n, *rest).to(device)

            def flat(x: Tensor) -> Tensor:
                x = sequences(x)
                return x.reshape(-1, *x.shape[2:])

            shape = rollout.states.shape[2:]
            first = rollout.states.reshape(chunks, length, n, *shape)[:, 0].reshape(chunks * n, *shape)
            obs = tree.tree_map(sequences, rollout.obs)
            recurrence = Recurrence(first.to(device), sequences(rollout.starts))
        return cls(
            obs,
            flat(rollout.actions),
            flat(rollout.log_probs),
            flat(rollout.values),
            flat(rollout.params),
            flat(advantages),
            flat(returns),
            recurrence,
        )

    @property
    def size(self) -> int:
        """Transitions."""
        return self.actions.shape[0]

    @property
    def units(self) -> int:
        """What a minibatch is drawn from: transitions, or whole sequences."""
        return self.size if self.recurrence is None else self.recurrence.starts.shape[1]

    def per_minibatch(self, batch_size: int) -> int:
        """Units in a minibatch of about ``batch_size`` transitions."""
        return (
            batch_size if self.recurrence is None else max(1, batch_size // self.recurrence.starts.shape[0])
        )

    def select(self, idx: Tensor) -> Batch:
        """The minibatch of rows (or sequences) ``idx``."""
        fields = (
            self.actions,
            self.log_prob_old,
            self.values_old,
            self.params_old,
            self.advantages,
            self.returns,
        )
        if self.recurrence is None:
            return Batch(tree.index(self.obs, idx), *(f[idx] for f in fields))
        length, s = self.recurrence.starts.shape

        def columns(x: Tensor) -> Tensor:
            return x.reshape(length, s, *x.shape[1:])[:, idx].reshape(length * len(idx), *x.shape[1:])

        recurrence = Recurrence(self.recurrence.state[idx], self.recurrence.starts[:, idx])
        return Batch(tree.index(self.obs, (slice(None), idx)), *(columns(f) for f in fields), recurrence)


def fit_critic(learner: Learner, obs: Tree, returns: Tensor) -> float:
    """Regress V_φ on the returns: minibatch Adam on Ê[(V − R)²]; returns the mean loss.

    ``critic_epochs`` passes in minibatches of ``critic_batch_size``. The gradient reaches
    only the critic's tower (and its own encoder: NPG and TRPO keep ``share_encoder`` off), so
    the policy is left as it is.
    """
    cfg, net, optim = learner.cfg, learner.agent.net, learner.optim
    n = returns.shape[0]
    total = torch.zeros(())
    count = 0
    with torch.no_grad():
        for _ in range(cfg.critic_epochs):
            for idx in torch.randperm(n, generator=learner.generator, device=returns.device).split(
                cfg.critic_batch_size
            ):
                out, values, cache = net.forward_keep(tree.index(obs, idx))
                loss, d_values = losses.value_loss(values, returns[idx])
                net.backward(cache, torch.zeros_like(out), d_values)
                optim.step()
                total += loss
                count += 1
    return float(total / count)
