"""What the replay-buffer methods share: config fields, acting into the buffer, the loop, checkpoints.

DQN, SAC, TD3 and DDPG alternate the same two phases, and differ only in how they explore
and what one gradient step does::

    for step = 1, 2, ...
        a ← uniformly random if step ≤ learning_starts else explore(s)       # ACT
        s', r ← env(a); D ← D ∪ {(s, a, r, s'_final, terminated, truncated)}  # STORE
        after_step()                                    # e.g. DQN's target copy every C steps
        every train_freq steps, once D holds enough:   train(gradient_steps)      # TRAIN

``train(n)`` is a training phase of n gradient steps, yielding each step's statistics: SAC,
TD3 and DDPG take n single steps; DQN draws the phase's n minibatches at once, as its target
network and the buffer stay fixed through a phase.

Every counter (``train_freq``, ``learning_starts``, target intervals, schedules) counts
environment transitions summed over the parallel envs, like ``total_steps``. Each
algorithm's learner is a dataclass with at least ``cfg, agent, replay, envs, obs, rng``
(exploration and minibatches), ``generator``, ``step, iteration, updates``; its agent has
``to_env(actions)``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from advantage.core import tree
from advantage.core.episodes import EpisodeStats
from advantage.core.normalize import ObsNormalizer
from advantage.core.optim import FlatOptimizer, flat_parameters
from advantage.core.parts import hp, part, require_positive, to_json
from advantage.core.replay import ReplayBuffer
from advantage.core.spaces import MASK_KEY, ObsLayout
from advantage.core.tree import Tree
from advantage.envs.atari import AtariPart
from advantage.envs.make import TaskPart, env_maker, training_envs
from advantage.envs.vec import VecEnv, env_spaces
from advantage.errors import ResumeWarning, TrainingError, UsageError
from advantage.nets import encoders, squashed_gaussian
from advantage.nets.device import configure_torch, resolve_device
from advantage.nets.mlp import MLP
from advantage.nets.part import NetPart
from advantage.nets.policy import masks_actions
from advantage.run.checkpoint import load_weights, restore_rng, rng_state, seed_global_rngs
from advantage.run.config import RunPart
from advantage.run.run import Run
from advantage.run.schema import BIT_GENERATOR, TORCH_RNG, count, nullable, optional, record, training_meta

OFF_POLICY_NET = {"hidden_sizes": (256, 256), "activation": "relu", "ortho_init": False}


@dataclass
class OffPolicyConfig:
    """The parts and fields every replay-buffer method has (defaults: Stable-Baselines3's SAC/TD3).

    Their networks read the ``net`` part's encoder and MLP fields; the actor and the critics share
    one encoder, trained by the critics' loss, and keep no memory."""

    run: RunPart = part(RunPart)
    task: TaskPart = part(TaskPart)
    atari: AtariPart = part(AtariPart)
    net: NetPart = part(NetPart, **OFF_POLICY_NET)
    agents: ClassVar[None] = None  # one agent: PettingZoo envs train on-policy

    num_envs: int = hp(1, "parallel envs; each of their steps adds one transition")
    buffer_size: int = hp(1_000_000, "replay capacity in transitions (checked against free memory)")
    learning_starts: int = hp(100, "uniformly random actions, and no training, for this many steps")
    batch_size: int = hp(256, "transitions per gradient step")
    learning_rate: float = hp(3e-4, "Adam step size")
    gamma: float = hp(0.99, "γ: discount")
    train_freq: int = hp(1, "env steps between training phases")
    gradient_steps: int = hp(1, "gradient steps in each training phase")
    tau: float = hp(0.005, "target update w⁻ ← τ w + (1 − τ) w⁻; 1 copies (hard update)")
    save_replay: bool = hp(False, "put the replay buffer in checkpoints, for an exact resume")
    log_every: int = hp(1000, "environment steps between progress.csv rows")
    augment: str = hp(
        "none", "SAC, TD3, DDPG on images: none | shift (DrQ's: each sampled image shifted by up to 4 pixels)"
    )

    def __post_init__(self) -> None:
        if self.net.memory != "none":
            raise UsageError(
                "the off-policy methods (sac, td3, ddpg, dqn) keep no memory; memory is for ppo, a2c, a3c "
                "and reinforce"
            )
        if not self.net.share_encoder:
            raise UsageError(
                "sac, td3, ddpg and dqn train one encoder, shared by the actor and the critics, by the "
                "critics' loss; leave share_encoder at true"
            )
        if self.augment not in AUGMENTATIONS:
            raise UsageError(f"augment must be one of {', '.join(AUGMENTATIONS)}, got '{self.augment}'")
        require_positive(self, "num_envs", "buffer_size", "batch_size", "learning_rate")
        require_positive(self, "train_freq", "gradient_steps", "log_every")
        if self.learning_starts < 0:
            raise UsageError(f"learning_starts must be 0 or more, got {self.learning_starts}")
        if not 0 <= self.gamma <= 1:
            raise UsageError(f"gamma must lie in [0, 1], got {self.gamma}")
        if not 0 < self.tau <= 1:
            raise UsageError(f"tau must lie in (0, 1], got {self.tau}")
        if self.batch_size > self.buffer_size:
            raise UsageError(
                f"batch_size ({self.batch_size}) must not exceed buffer_size ({self.buffer_size})"
            )

    @property
    def gsde_log_std(self) -> float | None:
        """The initial log σ of gSDE's noise matrix where the actor explores by it (SAC's
        ``use_sde``), else None."""
        return None


AUGMENTATIONS = ("none", "shift")
SHIFT_PIXELS = 4  # DrQ's pad for 84×84 frames


def observe_batch(learner: Any, obs: Tree) -> Tree:
    """A sampled minibatch's observations as :meth:`ContinuousAgent.features` reads them, each image
    randomly shifted when ``augment`` is ``shift`` (a fresh draw for s and for s')."""
    agent = learner.agent
    x = agent.observe(obs)
    if learner.cfg.augment == "shift" and agent.encoder is not None:
        x = encoders.random_shift(x, agent.layout, SHIFT_PIXELS, learner.generator)
    return x


# ------------------------------------------------------- the actor of SAC, TD3 and DDPG
@dataclass
class ContinuousAgent:
    """An actor for bounded Box actions, the observation normalizer, the action bounds.

    ``stochastic``: SAC's tanh-squashed Gaussian (the MLP gives μ and log σ of u, a = tanh u;
    with ``sde_log_std``, gSDE's: the MLP gives μ, clipped to ±SDE_MEAN_CLIP, and the noise is
    z(s) (σ ⊙ E) from its last hidden features, σ = exp(sde_log_std) ``[L, A]``); otherwise the
    deterministic a = tanh(MLP(s)) of TD3 and DDPG. Actions are on [−1, 1] and :meth:`to_env`
    maps them affinely to the env's bounds.

    Observations that are not all float vectors (images, Discrete, text, a Dict of them) go
    through ``encoder`` (:mod:`advantage.nets.encoders`), the one the critics and the actor share:
    the critics' loss trains it and the actor reads its features detached (SAC-AE, Yarats et al.
    2021; DrQ-v2). Float vectors need none: the MLPs read them as they are.
    """

    actor: MLP
    stochastic: bool
    obs_norm: ObsNormalizer | None
    layout: ObsLayout
    low: np.ndarray
    high: np.ndarray
    device: torch.device
    sde_log_std: nn.Parameter | None = None
    encoder: nn.Module | None = None

    def observe(self, obs: Tree) -> Tree:
        """Observations (NumPy or tensors, leaves ``[B, ...]``) → what :meth:`features` reads,
        normalized with the current, frozen statistics: without an encoder the float vector
        ``[B, D]`` (a Dict's vectors concatenated in key order), else the tree in storage dtypes."""
        if self.encoder is not None:  # a replay minibatch is in storage dtypes already, on the device
            stored = obs if isinstance(tree.leaves(obs)[0], Tensor) else self.layout.stored(obs)
            x = tree.to_tensor(stored, self.device)
            return x if self.obs_norm is None else self.obs_norm.tensor(x)
        x = tree.tree_map(lambda v: torch.as_tensor(v, device=self.device).float(), obs)
        if self.obs_norm is not None:
            x = self.obs_norm.tensor(x)
        if not isinstance(x, dict):
            return x.reshape(x.shape[0], -1)
        return torch.cat([v.reshape(v.shape[0], -1) for v in x.values()], 1)

    def features(self, x: Tree) -> Tensor:
        """The MLPs' input ``[B, F]`` for :meth:`observe`'s output: the encoder's features (with
        autograd: the critics' loss trains it), or the vector itself."""
        return x if self.encoder is None else self.encoder(x)

    def mean(self, out: Tensor) -> Tensor:
        """The pre-tanh mean in the actor's output ``[B, out]`` (out-of-place ops: also for export)."""
        if not self.stochastic:
            return out
        if self.sde_log_std is not None:
            return out.clamp(-squashed_gaussian.SDE_MEAN_CLIP, squashed_gaussian.SDE_MEAN_CLIP)
        return out.chunk(2, dim=-1)[0]

    def act(
        self,
        x: Tensor,
        generator: torch.Generator | None,
        deterministic: bool = False,
        exploration: Tensor | None = None,
    ) -> Tensor:
        """Actions on [−1, 1]: SAC's tanh(μ + σ ε) (tanh(μ) when ``deterministic``), or TD3's
        and DDPG's tanh(μ_θ(s)). gSDE: tanh(μ + z (σ ⊙ E)) with ``exploration`` the matrices E
        ``[B, L, A]`` (training holds them for many steps), else a fresh E per row."""
        x = self.features(x)
        if self.sde_log_std is None or deterministic:
            out = self.actor.tower(0, x)
            if not self.stochastic or deterministic:
                return torch.tanh(self.mean(out))
            mean, log_std = out.chunk(2, dim=-1)
            return squashed_gaussian.action(mean, log_std, generator)
        out, latent = self.actor.features(x)
        latent = latent[0]
        if exploration is None:
            exploration = self.exploration(x.shape[0], generator)
        noise = squashed_gaussian.sde_noise(latent, self.sde_log_std, exploration)
        return torch.tanh(self.mean(out[0]) + noise)

    def exploration(self, n: int, generator: torch.Generator | None) -> Tensor:
        """n gSDE matrices E ~ N(0, I) ``[n, L, A]``, from ``generator``."""
        assert self.sde_log_std is not None
        shape = (n, *self.sde_log_std.shape)
        return torch.randn(shape, generator=generator, device=self.device, dtype=self.sde_log_std.dtype)

    def to_env(self, actions: np.ndarray) -> np.ndarray:
        """[−1, 1] → [low, high], affinely, in the action space's dtype."""
        scaled = self.low + (np.asarray(actions, dtype=self.low.dtype) + 1) * 0.5 * (self.high - self.low)
        return scaled.astype(self.low.dtype, copy=False)

    @torch.inference_mode()
    def actions(self, obs: Tree, deterministic: bool = True, generator: torch.Generator | None = None):
        """Env actions for a batch as the vector env holds it (leaves ``[B, ...]``). Deterministic:
        tanh(μ) for SAC; TD3 and DDPG are deterministic either way (their exploration noise is training's)."""
        return self.to_env(self.act(self.observe(obs), generator, deterministic).cpu().numpy())

    def predict(self, obs: Any, deterministic: bool = True, generator: torch.Generator | None = None):
        """:meth:`actions` for one raw observation (as ``env.step`` returns it) or a batch of them."""
        batch, single = self.layout.batch(obs)
        out = self.actions(batch, deterministic, generator)
        return out[0] if single else out


def continuous_spaces(algo: str, env: str, observation_space: gym.Space, action_space: gym.Space) -> None:
    """UsageError unless actions are a bounded Box."""
    if not isinstance(action_space, gym.spaces.Box):
        raise UsageError(
            f"{algo} needs Box (continuous) actions; {env} has {action_space}. "
            "For Discrete actions use dqn or ppo"
        )
    if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
        raise UsageError(
            f"{algo} squashes actions into the env's bounds, but {env}'s are unbounded "
            f"({action_space}); wrap the env to give its actions finite bounds"
        )


def build_continuous_agent(
    cfg: OffPolicyConfig, algo: str, observation_space: gym.Space, action_space: gym.Space, stochastic: bool
) -> ContinuousAgent:
    """The actor MLP (``cfg.net``'s widths and activation), after the shared encoder if the observations
    need one, seeded by ``cfg.run.seed``, on ``cfg.run.device``."""
    continuous_spaces(algo, cfg.task.env, observation_space, action_space)
    layout = ObsLayout(observation_space)
    masks_actions(
        layout, cfg.task.action_mask, action_space, algo
    )  # an action_mask is refused: these actions are Box
    torch.manual_seed(cfg.run.seed)
    encoder = None
    if any(leaf.kind != "vector" for leaf in layout.leaves) or cfg.net.encoder not in ("auto", "mlp"):
        encoder = encoders.build_encoder(layout, cfg.net)
    width = encoder.out_dim if encoder is not None else sum(leaf.size for leaf in layout.leaves)
    act_dim = int(np.prod(action_space.shape))
    sde = stochastic and cfg.gsde_log_std is not None
    outputs = (2 if stochastic and not sde else 1) * act_dim  # SAC: μ and log σ, unless gSDE's σ
    actor = MLP(
        [width, *cfg.net.hidden_sizes, outputs], activation=cfg.net.activation, layer_norm=cfg.net.layer_norm
    )
    device = resolve_device(cfg.run.device, actor if encoder is None else nn.ModuleList([encoder, actor]))
    actor.to(device)
    if encoder is not None:
        encoder.to(device)
    sde_log_std = None
    if sde:  # one σ per (feature, action): the matrix E's scale
        shape = (cfg.net.hidden_sizes[-1], act_dim)
        sde_log_std = nn.Parameter(torch.full(shape, cfg.gsde_log_std, device=device))
    obs_norm = ObsNormalizer(layout) if cfg.norm_obs else None
    # in the space's own dtype: the env state in checkpoints replays exactly these actions
    low, high = (np.asarray(b, dtype=action_space.dtype) for b in (action_space.low, action_space.high))
    return ContinuousAgent(actor, stochastic, obs_norm, layout, low, high, device, sde_log_std, encoder)


@dataclass
class ActorCriticParts:
    """What SAC, TD3 and DDPG build alike: envs, actor, replay, critics and their target, Adam."""

    envs: VecEnv
    agent: ContinuousAgent
    replay: ReplayBuffer
    critic: MLP  # n_critics towers of Q(s, a)
    critic_target: MLP
    target_params: Tensor  # the target critics' weights as one flat buffer
    actor_optim: FlatOptimizer
    critic_optim: FlatOptimizer
    obs: np.ndarray


def build_actor_critic(cfg: OffPolicyConfig, algo: str, stochastic: bool, n_critics: int) -> ActorCriticParts:
    """The parts for a fresh run; bad input raises UsageError (and closes the envs)."""
    configure_torch(cfg.run.torch_threads, cfg.run.matmul_precision)
    seed_global_rngs(cfg.run.seed)
    envs = training_envs(cfg.task, cfg.atari, cfg.num_envs, cfg.run.seed)
    act_space = envs.single_action_space
    try:
        agent = build_continuous_agent(cfg, algo, envs.single_observation_space, act_space, stochastic)
        replay = ReplayBuffer(cfg.buffer_size, agent.layout, act_space.shape, np.float32, agent.device)
    except UsageError:
        envs.close()
        raise
    sizes = [agent.actor.weights[0].shape[1] + int(np.prod(act_space.shape)), *cfg.net.hidden_sizes, 1]
    critic = MLP(sizes, n_critics, cfg.net.activation, cfg.net.layer_norm).to(agent.device)
    critic_target = MLP(sizes, n_critics, cfg.net.activation, cfg.net.layer_norm)
    critic_target.to(agent.device).requires_grad_(False)
    actor_optim = FlatOptimizer(agent.actor, cfg.learning_rate)
    # the critics' loss trains the shared encoder: its parameters follow the critics' in their buffer
    critic_optim = FlatOptimizer(nn.ModuleList([critic, *encoder_of(agent)]), cfg.learning_rate)
    target_params = flat_parameters(critic_target)
    target_params.copy_(critic_optim.params[: target_params.numel()])
    obs = envs.reset()
    if agent.obs_norm is not None:
        agent.obs_norm.update(obs)
    return ActorCriticParts(
        envs, agent, replay, critic, critic_target, target_params, actor_optim, critic_optim, obs
    )


def encoder_of(agent: ContinuousAgent) -> list[nn.Module]:
    """The agent's encoder if it has one with parameters (the critics' optimizer trains it)."""
    return [agent.encoder] if encoders.has_parameters(agent.encoder) else []


def online_critics(learner: Any) -> Tensor:
    """The online critics' weights, as the target's layout has them: the leading part of the
    critics' optimizer buffer (the shared encoder, if any, follows)."""
    return learner.critic_optim.params[: learner.target_params.numel()]


def update_obs_stats(learner: Any) -> None:
    """Fold the newest observations into the agent's normalizer, if it has one (``after_step``)."""
    if learner.agent.obs_norm is not None:
        learner.agent.obs_norm.update(learner.obs)


def continuous_checkpoint(learner: Any, algo: str, tensors: dict[str, Tensor]) -> tuple[dict, dict]:
    """:func:`checkpoint_common` plus the actor and critic weights, their optimizers and the
    observation statistics, which SAC, TD3 and DDPG all have."""
    agent = learner.agent
    tensors = tensors | {f"actor.{k}": v for k, v in agent.actor.state_dict().items()}
    tensors |= {f"critic.{k}": v for k, v in learner.critic.state_dict().items()}
    if agent.encoder is not None:
        tensors |= {f"encoder.{k}": v for k, v in agent.encoder.state_dict().items()}
    tensors["critic_target.params"] = learner.target_params
    tensors |= learner.actor_optim.state_dict("actor_optim") | learner.critic_optim.state_dict("critic_optim")
    if agent.obs_norm is not None:
        tensors |= agent.obs_norm.state_dict("obs_norm")
    return checkpoint_common(learner, algo, tensors)


def continuous_restore(learner: Any, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    load_weights(learner.agent.actor, tensors, "actor")
    if learner.agent.encoder is not None:
        load_weights(learner.agent.encoder, tensors, "encoder")
    load_weights(learner.critic, tensors, "critic")
    learner.target_params.copy_(tensors["critic_target.params"])
    learner.actor_optim.load_state_dict(tensors, "actor_optim")
    learner.critic_optim.load_state_dict(tensors, "critic_optim")
    if learner.agent.obs_norm is not None:
        learner.agent.obs_norm.load_state_dict(tensors, "obs_norm")
    restore_common(learner, tensors, meta)


def load_continuous_agent(
    cfg: OffPolicyConfig, algo: str, tensors: dict[str, Tensor], stochastic: bool
) -> ContinuousAgent:
    observation_space, action_space = env_spaces(env_maker(cfg.task, cfg.atari))
    agent = build_continuous_agent(cfg, algo, observation_space, action_space, stochastic)
    load_weights(agent.actor, tensors, "actor")
    if agent.encoder is not None:
        load_weights(agent.encoder, tensors, "encoder")
    if agent.sde_log_std is not None:
        with torch.no_grad():
            agent.sde_log_std.copy_(tensors["sde_log_std"])
    if agent.obs_norm is not None:
        agent.obs_norm.load_state_dict(tensors, "obs_norm")
    return agent


def soft_update(target: Tensor, online: Tensor, tau: float) -> None:
    """w⁻ ← τ w + (1 − τ) w⁻ (Lillicrap et al. 2015); τ = 1 is the hard copy of Mnih et al. 2015."""
    if tau == 1.0:
        target.copy_(online)
    else:
        target.lerp_(online, tau)


def warmup(cfg: OffPolicyConfig) -> int:
    """Transitions the buffer must hold before training, also after a resume that did not restore it."""
    return max(cfg.batch_size, min(cfg.learning_starts, cfg.buffer_size))


def crossed(step: int, n: int, every: int) -> bool:
    """Whether the last ``n`` steps, ending at ``step``, passed a multiple of ``every``."""
    return step // every != (step - n) // every


def random_actions(
    space: gym.Space, n: int, rng: np.random.Generator, valid: np.ndarray | None = None
) -> np.ndarray:
    """Uniform actions for the warm-up (and ε-greedy's random ones): Discrete indices, or Box
    actions on the [−1, 1] scale the agents store (``agent.to_env`` maps them to the env's
    bounds). ``valid`` ``[n, A]``: an action mask, and the draw is uniform over each row's valid
    actions."""
    if valid is not None:
        return np.where(np.asarray(valid, dtype=bool), rng.random(np.shape(valid)), -1.0).argmax(1)
    if isinstance(space, gym.spaces.Discrete):
        return rng.integers(0, int(space.n), n)
    return rng.uniform(-1.0, 1.0, (n, *space.shape)).astype(np.float32)


def action_mask(learner: Any, obs: Tree) -> np.ndarray | None:
    """The observations' action mask if the agent masks its actions (DQN's), else None."""
    return obs[MASK_KEY] if getattr(learner.agent, "masked", False) else None


def act_and_store(learner: Any, explore: Callable[[np.ndarray], np.ndarray]) -> EpisodeStats:
    """ACT and STORE: one step of every env; returns the episodes that finished.

    ``explore(obs)`` gives the actions as stored (after ``learning_starts``); the env gets
    ``learner.agent.to_env`` of them. The stored next observation of an ended episode is its
    real last one, so a time limit bootstraps from it and only a termination cuts the return.
    """
    cfg, obs = learner.cfg, learner.obs
    if learner.step < cfg.learning_starts:
        space = learner.envs.single_action_space
        actions = random_actions(space, cfg.num_envs, learner.rng, action_mask(learner, obs))
    else:
        actions = explore(obs)
    next_obs, rewards, terminated, truncated, final_obs, episodes = learner.envs.step(
        learner.agent.to_env(actions)
    )
    real_next = next_obs
    if final_obs is not None:
        ended = terminated | truncated

        def last(final: np.ndarray, following: np.ndarray) -> np.ndarray:
            return np.where(ended.reshape(-1, *[1] * (following.ndim - 1)), final, following)

        real_next = tree.tree_map(last, final_obs, next_obs)
    learner.replay.add(obs, actions, rewards, real_next, terminated, truncated)
    learner.obs = next_obs
    learner.step += cfg.num_envs
    return episodes


def train_loop(
    learner: Any,
    run: Run,
    explore: Callable[[np.ndarray], np.ndarray],
    train: Callable[[int], Iterable[dict[str, Tensor]]],
    checkpoint: Callable[[], tuple[dict[str, Tensor], dict[str, Any]]],
    after_step: Callable[[], None] | None = None,
    extra_stats: Callable[[], dict[str, float]] | None = None,
) -> None:
    """The loop of the module docstring; logs at every multiple of ``log_every`` steps and at each
    checkpoint, which comes every ``checkpoint_every`` steps, however the two compare."""
    cfg, n = learner.cfg, learner.cfg.num_envs
    with run.progress(learner.step, cfg.run.total_steps):
        while learner.step < cfg.run.total_steps and not run.stop_requested:
            learner.iteration += 1
            finished = EpisodeStats()
            # per set of statistic names (TD3's actor loss comes every other step): their sums
            # stacked in one tensor, one add per update, and how many updates gave that set
            sums: dict[tuple[str, ...], Tensor] = {}
            counts: dict[tuple[str, ...], int] = {}
            while learner.step < cfg.run.total_steps:
                episodes = act_and_store(learner, explore)
                finished.extend(episodes)
                if after_step is not None:
                    after_step()
                ready = learner.step > cfg.learning_starts and learner.replay.transitions >= warmup(cfg)
                if ready and crossed(learner.step, n, cfg.train_freq):
                    for out in train(cfg.gradient_steps):
                        keys, values = tuple(out), torch.stack(tuple(out.values()))
                        sums[keys] = sums[keys] + values if keys in sums else values
                        counts[keys] = counts.get(keys, 0) + 1
                        learner.updates += 1
                if crossed(learner.step, n, cfg.log_every) or run.checkpoint_due(learner.step):
                    break
            stats = mean_stats(sums, counts)
            if not all(math.isfinite(v) for v in stats.values()):
                raise TrainingError(
                    f"non-finite loss at step {learner.step}; lower learning_rate, or turn on norm_obs"
                )
            stats |= (extra_stats() if extra_stats is not None else {}) | {"updates": float(learner.updates)}
            run.log(learner.step, stats, finished)
            run.maybe_checkpoint(learner.step, checkpoint)
    run.finish(learner.step, checkpoint)


def mean_stats(sums: dict[tuple[str, ...], Tensor], counts: dict[tuple[str, ...], int]) -> dict[str, float]:
    """Each statistic's mean over the updates that gave it, from the loop's stacked sums."""
    total: dict[str, float] = {}
    n: dict[str, int] = {}
    for keys, values in sums.items():
        for key, value in zip(keys, values.cpu().tolist(), strict=True):
            total[key] = total.get(key, 0.0) + value
            n[key] = n.get(key, 0) + counts[keys]
    return {key: total[key] / n[key] for key in total}


def checkpoint_common(learner: Any, algo: str, tensors: dict[str, Tensor]) -> tuple[dict, dict]:
    """Add what every off-policy learner saves to the algorithm's own ``tensors``: RNGs,
    counters, env state, and the replay buffer if ``save_replay``."""
    rng_tensors, rng_meta = rng_state(learner.generator)
    tensors = tensors | rng_tensors
    replay_meta = None
    if learner.cfg.save_replay:
        replay_tensors, replay_meta = learner.replay.state_dict("replay")
        tensors |= replay_tensors
    meta = {
        "algo": algo,
        "config": to_json(learner.cfg),
        "step": learner.step,
        "iteration": learner.iteration,
        "updates": learner.updates,
        "env_state": learner.envs.state(),
        "rng": rng_meta,
        "explore_rng": learner.rng.bit_generator.state,
        "replay": replay_meta,
    }
    return tensors, meta


# the schema of checkpoint_common's meta
META = training_meta(
    updates=count,
    rng=TORCH_RNG,
    explore_rng=BIT_GENERATOR,
    replay=nullable(
        record(pos=count, size=count, cuts=optional(count), primed=optional(count))
    ),  # FrameReplay's
)


def restore_common(learner: Any, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """The counterpart of :func:`checkpoint_common`; warns (ResumeWarning) without a replay."""
    restore_rng(learner.generator, tensors, meta["rng"])
    learner.rng.bit_generator.state = meta["explore_rng"]
    learner.step, learner.iteration = int(meta["step"]), int(meta["iteration"])
    learner.updates = int(meta["updates"])
    learner.obs = learner.envs.restore(meta["env_state"])
    if meta.get("replay") is not None:
        learner.replay.load_state_dict(tensors, "replay", meta["replay"])
    else:
        if hasattr(learner.replay, "prime"):  # stacked frames: the games go on mid-stack
            learner.replay.prime(learner.obs)
        warnings.warn(
            ResumeWarning(
                "this checkpoint has no replay buffer (train with --save-replay for an exact resume): "
                f"training goes on once {warmup(learner.cfg):,} new transitions are stored, and will "
                "not match an uninterrupted run"
            ),
            stacklevel=3,
        )
