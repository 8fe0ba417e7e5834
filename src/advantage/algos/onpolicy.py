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

from advantage.core import losses
from advantage.core.normalize import ObsNormalizer, RewardScaler
from advantage.core.optim import FlatOptimizer
from advantage.core.returns import explained_variance, gae
from advantage.core.rollout import Rollout, collect
from advantage.envs.make import env_factory
from advantage.envs.vec import EpisodeStats, VecEnv
from advantage.errors import TrainingError, UsageError
from advantage.nets.actor_critic import ActorCritic
from advantage.nets.device import configure_torch, resolve_device
from advantage.nets.distributions import distribution_for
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
    norm_obs: bool = hp(False, "normalize observations by running mean/std (saved in checkpoints)")
    norm_reward: bool = hp(False, "scale rewards by the running std of the discounted return")

    def __post_init__(self) -> None:
        super().__post_init__()
        self.check_network()


@dataclass
class Agent:
    """Policy network + observation normalizer + how actions reach the env."""

    net: ActorCritic
    obs_norm: ObsNormalizer | None
    obs_shape: tuple[int, ...]
    action_space: gym.Space
    device: torch.device

    def observe(self, obs: np.ndarray) -> Tensor:
        """Raw env observations → the network's input tensor (normalized, frozen stats)."""
        if self.obs_norm is not None:
            obs = self.obs_norm(obs)
        return torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)

    def to_env(self, actions: Tensor) -> np.ndarray:
        """Sampled actions → what the env takes: Box actions clipped to the bounds."""
        a = actions.cpu().numpy()
        if isinstance(self.action_space, gym.spaces.Box):
            return np.clip(a, self.action_space.low, self.action_space.high)
        return a

    @torch.inference_mode()
    def predict(self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None):
        """Actions for a batch ``[B, *obs_shape]`` or a single observation."""
        obs = np.asarray(obs)
        single = obs.shape == self.obs_shape
        batch = obs[None] if single else obs
        actions, _, _, _ = self.net.act(self.observe(batch), generator, deterministic)
        out = self.to_env(actions)
        return out[0] if single else out

    def state_dict(self) -> dict[str, Tensor]:
        tensors = {f"agent.{k}": v for k, v in self.net.state_dict().items()}
        if self.obs_norm is not None:
            tensors |= self.obs_norm.stats.state_dict("obs_norm")
        return tensors

    def load_state_dict(self, tensors: dict[str, Tensor]) -> None:
        load_weights(self.net, tensors, "agent")
        if self.obs_norm is not None:
            self.obs_norm.stats.load_state_dict(tensors, "obs_norm")


def build_agent(cfg: Any, algo: str, observation_space: gym.Space, action_space: gym.Space) -> Agent:
    """The agent for ``cfg`` with freshly initialized weights (seeded by ``cfg.seed``)."""
    if not isinstance(observation_space, gym.spaces.Box):
        raise UsageError(
            f"{algo} needs Box observations; this env has {observation_space}. "
            "Wrap it to produce a Box (e.g. one-hot a Discrete state)"
        )
    dist = distribution_for(action_space, algo, getattr(cfg, "log_std_init", 0.0))
    torch.manual_seed(cfg.seed)
    obs_dim = int(np.prod(observation_space.shape))
    net = ActorCritic(obs_dim, dist, tuple(cfg.hidden_sizes), cfg.activation, cfg.ortho_init)
    device = resolve_device(cfg.device, sum(p.numel() for p in net.parameters()))
    net.to(device)
    obs_norm = ObsNormalizer(observation_space.shape) if cfg.norm_obs else None
    return Agent(net, obs_norm, tuple(observation_space.shape), action_space, device)


@dataclass
class Learner:
    """Everything a training run carries from one iteration to the next."""

    cfg: Any
    agent: Agent
    optim: FlatOptimizer
    envs: VecEnv
    obs: np.ndarray  # raw observations to continue from
    reward_scale: RewardScaler | None
    generator: torch.Generator
    rollout: Rollout | None = None  # the T × N storage each iteration refills
    step: int = 0
    iteration: int = 0
    extra: dict = dataclasses.field(default_factory=dict)  # algorithm-specific scalars (e.g. KL β)


def build_learner(cfg: Any, algo: str) -> Learner:
    """Envs, agent, optimizer and generator for a fresh run; bad input raises UsageError."""
    configure_torch(cfg.torch_threads, cfg.matmul_precision)
    seed_global_rngs(cfg.seed)
    make = env_factory(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)
    envs = VecEnv(make, cfg.num_envs, cfg.seed)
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
        agent.obs_norm.stats.update(obs)
    reward_scale = RewardScaler(cfg.num_envs, cfg.gamma) if cfg.norm_reward else None
    return Learner(cfg, agent, optim, envs, obs, reward_scale, generator, rollout)


def learner_checkpoint(learner: Learner, algo: str) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """(tensors, meta) of the whole training state, for an exact resume."""
    tensors = learner.agent.state_dict() | learner.optim.state_dict("optim")
    if learner.reward_scale is not None:
        tensors |= learner.reward_scale.state_dict("reward_scale")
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
    restore_rng(learner.generator, tensors, meta["rng"])
    learner.step = int(meta["step"])
    learner.iteration = int(meta["iteration"])
    learner.extra = dict(meta["extra"])
    learner.obs = learner.envs.restore(meta["env_state"])


def load_agent(cfg: Any, tensors: dict[str, Tensor], algo: str) -> Agent:
    """The trained agent of a checkpoint, for evaluation and prediction (no optimizer, no envs)."""
    env = env_factory(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)()
    try:
        agent = build_agent(cfg, algo, env.observation_space, env.action_space)
    finally:
        env.close()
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
        agent.obs_shape,
        dist.action_shape,
        dist.action_dtype,
        dist.param_dim,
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
            lambda obs: agent.net.act(obs, learner.generator),
            agent.net.value,
            rollout,
            learner.obs,
            agent.to_env,
            agent.obs_norm,
            learner.reward_scale,
            agent.device,
        )
    learner.step += rollout.obs.shape[0] * rollout.obs.shape[1]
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
    """A rollout flattened to ``[B, ...]`` with the old policy's numbers and the targets."""

    obs: Tensor
    actions: Tensor
    log_prob_old: Tensor
    values_old: Tensor
    params_old: Tensor
    advantages: Tensor
    returns: Tensor

    @classmethod
    def of(cls, rollout: Rollout, advantages: Tensor, returns: Tensor, device: torch.device) -> Batch:
        """Flatten (time, env) into one batch axis, on the device the update runs on."""
        n = rollout.obs.shape[0] * rollout.obs.shape[1]
        flat = (
            rollout.obs.reshape(n, *rollout.obs.shape[2:]),
            rollout.actions.reshape(n, *rollout.actions.shape[2:]),
            rollout.log_probs.reshape(n),
            rollout.values.reshape(n),
            rollout.params.reshape(n, -1),
            advantages.reshape(n),
            returns.reshape(n),
        )
        return cls(*(t.to(device) for t in flat))

    def select(self, idx: Tensor) -> Batch:
        return Batch(*(t[idx] for t in vars(self).values()))


def fit_critic(learner: Learner, obs: Tensor, returns: Tensor) -> float:
    """Regress V_φ on the returns: minibatch Adam on Ê[(V − R)²]; returns the mean loss.

    ``critic_epochs`` passes in minibatches of ``critic_batch_size``. The gradient
    reaches only the critic's tower, so the policy is left as it is.
    """
    cfg, net, optim = learner.cfg, learner.agent.net, learner.optim
    n = obs.shape[0]
    total = torch.zeros(())
    count = 0
    with torch.no_grad():
        for _ in range(cfg.critic_epochs):
            for idx in torch.randperm(n, generator=learner.generator, device=obs.device).split(
                cfg.critic_batch_size
            ):
                optim.zero_grad()
                out, values, inputs = net.forward_keep(obs[idx])
                loss, d_values = losses.value_loss(values, returns[idx])
                net.backward(inputs, torch.zeros_like(out), d_values)
                optim.step()
                total += loss
                count += 1
    return float(total / count)
