"""What the on-policy actor-critic methods share: the agent's parts, built and saved alike.

:class:`Agent` bundles the policy network with the observation normalizer and the
action-space plumbing; it is what a checkpoint restores for evaluation and what
``predict`` runs. :class:`Learner` adds what training needs on top (envs, optimizer,
generator, counters). These are containers; the algorithms are functions over them.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from advantage import distributed
from advantage.algos import curiosity
from advantage.algos.curiosity import CuriosityPart
from advantage.algos.selfplay import OpponentPool
from advantage.core import tree
from advantage.core.episodes import EpisodeStats, agent_rows
from advantage.core.normalize import ObsNormalizer, RewardScaler, ValueNorm
from advantage.core.optim import FlatOptimizer, gradient_step
from advantage.core.parts import hp, part, to_json
from advantage.core.recurrence import Recurrence
from advantage.core.returns import explained_variance, gae
from advantage.core.rollout import Carry, Policy, Rollout, collect
from advantage.core.rows import Rows
from advantage.core.spaces import ObsLayout
from advantage.core.tree import Tree
from advantage.distributed import Solo
from advantage.envs.atari import AtariPart
from advantage.envs.make import TaskPart, env_maker, training_envs
from advantage.envs.multiagent import AgentsPart
from advantage.envs.selfplay import FIXED, TurnVecEnv, fixed_opponent
from advantage.envs.vec import VecEnv, env_spaces
from advantage.errors import CheckpointError, TrainingError, UsageError
from advantage.nets import memory as memories
from advantage.nets.device import configure_torch, resolve_device
from advantage.nets.distributions import distribution_for
from advantage.nets.part import NetPart
from advantage.nets.policy import ActorCritic, build_front, masks_actions
from advantage.run.checkpoint import load_weights, restore_rng, rng_state, seed_global_rngs
from advantage.run.config import RunPart
from advantage.run.run import Run
from advantage.run.schema import TORCH_RNG, count, items, mapping, optional, real, record, training_meta


@dataclass
class ActorCriticConfig:
    """What every on-policy algorithm's config has: the run, the task, Atari's preprocessing, the
    network, a curiosity bonus, and the family's own fields (normalization, DD-PPO, sequences).

    An algorithm's config adds its hyperparameters (every one has ``num_envs``, ``learning_rate``,
    ``gamma`` and ``optimizer_kwargs``), and says how it collects and trains through the
    properties below."""

    run: RunPart = part(RunPart)
    task: TaskPart = part(TaskPart)
    atari: AtariPart = part(AtariPart)
    net: NetPart = part(NetPart)
    curiosity: CuriosityPart = part(CuriosityPart)
    agents: AgentsPart = part(AgentsPart)
    log_std_init: float = hp(0.0, "initial log σ of the Gaussian policy (Box actions; gSDE's σ matrix)")
    use_sde: bool = hp(
        False, "gSDE (Box actions): exploration noise linear in the policy's last hidden features"
    )
    sde_sample_freq: int = hp(-1, "gSDE: env steps between new noise matrices; -1: one per collection")
    seq_len: int = hp(
        0,
        "with memory: train on sequences of this many steps (0: the longest that divides num_steps "
        "and is at most batch_size / 4, so that a minibatch of batch_size transitions holds several)",
    )
    norm_obs: bool = hp(
        False, "normalize float-vector observations by running mean/std (saved in checkpoints)"
    )
    norm_reward: bool = hp(False, "scale rewards by the running std of the discounted return")
    sync_frac: float = hp(
        0.6, "DD-PPO: once this fraction of the ranks has a whole rollout, the rest stop (1: never)"
    )
    min_rollout: float = hp(0.25, "DD-PPO: a rank stopped early keeps at least this fraction of its rollout")

    def __post_init__(self) -> None:
        if not 0 < self.sync_frac <= 1 or not 0 < self.min_rollout <= 1:
            raise UsageError(
                f"sync_frac and min_rollout are fractions in (0, 1], got {self.sync_frac} and "
                f"{self.min_rollout}"
            )
        if self.sde_sample_freq == 0 or self.sde_sample_freq < -1:
            raise UsageError(
                f"sde_sample_freq must be a positive step count or -1, got {self.sde_sample_freq}"
            )
        if self.use_sde and not self.net.hidden_sizes:
            raise UsageError("use_sde needs a hidden layer (its noise is linear in the last one's features)")
        steps = self.rollout_steps
        if self.seq_len < 0 or (steps and self.seq_len and steps % self.seq_len):
            raise UsageError(
                f"seq_len must divide num_steps ({steps}) into whole sequences (0: chosen to fit "
                f"batch_size), got {self.seq_len}"
            )
        batch = self.minibatch_rows
        if self.net.memory != "none" and batch and self.seq_len > batch:
            raise UsageError(
                f"seq_len ({self.seq_len}) is longer than batch_size ({batch}): a minibatch of batch_size "
                "transitions holds whole sequences; lower seq_len (0 chooses one) or raise batch_size"
            )

    @property
    def rollout_steps(self) -> int:
        """Steps per env of each rollout (``num_steps``); 0 where the algorithm collects whole
        episodes instead (REINFORCE)."""
        return 0

    @property
    def minibatch_rows(self) -> int:
        """Transitions per minibatch (PPO's ``batch_size``); 0 where each step takes the whole
        rollout (A2C, NPG, TRPO)."""
        return 0

    @property
    def update_epochs(self) -> int:
        """Passes over each rollout (PPO's ``epochs``); 1 elsewhere."""
        return 1

    @property
    def value_normalized(self) -> bool:
        """Whether the critic learns whitened values (PPO's ``norm_value``: :class:`ValueNorm`)."""
        return False

    @property
    def critic_apart(self) -> bool:
        """Whether the critic's regression steps apart from the policy's (REINFORCE's value
        baseline), on an optimizer of its own parameters so that it does not move π."""
        return False

    @property
    def sequence_length(self) -> int:
        """Steps per training sequence of a recurrent policy: ``seq_len``, or (0) the longest divisor
        of ``num_steps`` of at most batch_size / 4 steps, so that a minibatch of ``batch_size``
        transitions holds at least four sequences (A2C, whose minibatch is the rollout: all of it).
        Two of 32 steps were measured at PPO's defaults and learned no better over seeds
        (benchmarks/README.md, "Memory at plain defaults")."""
        steps = self.rollout_steps
        if self.seq_len or not steps:
            return self.seq_len or steps
        batch = self.minibatch_rows
        if not batch:
            return steps
        longest = max(1, batch // 4)
        return max(d for d in range(1, min(steps, longest) + 1) if steps % d == 0)


@dataclass
class Agent:
    """Policy network + observation normalizer + how observations and actions reach it."""

    net: ActorCritic
    obs_norm: ObsNormalizer | None
    layout: ObsLayout
    action_space: gym.Space
    device: torch.device
    carry: Carry | None = None  # a recurrent agent's memory between calls of ``actions``
    value_norm: ValueNorm | None = None  # the critic's outputs are whitened values (norm_value)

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
        if self.value_norm is not None:
            tensors |= self.value_norm.state_dict("value_norm")
        return tensors

    def load_state_dict(self, tensors: dict[str, Tensor]) -> None:
        self.layout.check_state_dict(tensors, "observations")
        load_weights(self.net, tensors, "agent")
        if self.obs_norm is not None:
            self.obs_norm.load_state_dict(tensors, "obs_norm")
        if self.value_norm is not None:
            self.value_norm.load_state_dict(tensors, "value_norm")


def build_agent(
    cfg: ActorCriticConfig,
    algo: str,
    observation_space: gym.Space,
    action_space: gym.Space,
    group: Solo | None = None,
) -> Agent:
    """The agent for ``cfg`` with freshly initialized weights (seeded by ``cfg.run.seed``); a rank of an
    NCCL job puts it on its own GPU."""
    layout = ObsLayout(observation_space)
    sde_latent = cfg.net.hidden_sizes[-1] if cfg.use_sde else 0
    dist = distribution_for(action_space, algo, cfg.log_std_init, sde_latent)
    masked = masks_actions(layout, cfg.task.action_mask, action_space, algo)
    torch.manual_seed(cfg.run.seed)
    front = build_front(layout, cfg.net, towers=2, masked=masked)
    heads = 1 if cfg.curiosity.intrinsic == "none" else 2  # a bonus's return: the second head
    net = ActorCritic(
        front,
        dist,
        tuple(cfg.net.hidden_sizes),
        cfg.net.activation,
        cfg.net.ortho_init,
        heads,
        masked,
        layout.groups,
        cfg.net.layer_norm,
    )
    device = resolve_device(cfg.run.device, net)
    if group is not None and device.type == "cuda" and group.world > 1:
        device = torch.device("cuda", group.local_rank)
    net.to(device)
    obs_norm = ObsNormalizer(layout) if cfg.norm_obs else None
    value_norm = ValueNorm() if cfg.value_normalized else None
    return Agent(net, obs_norm, layout, action_space, device, value_norm=value_norm)


@dataclass
class Learner:
    """Everything a training run carries from one iteration to the next."""

    cfg: ActorCriticConfig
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
    group: Solo = dataclasses.field(default_factory=Solo)  # the DD-PPO job this learner is a rank of
    collected: list[int] = dataclasses.field(default_factory=list)  # each rank's steps of the last rollout
    stats_before: Any = None  # DD-PPO: the running statistics as every rank had them (see merge)
    curiosity: curiosity.Curiosity | None = None  # the intrinsic reward's networks and statistics
    critic_optim: FlatOptimizer | None = None  # REINFORCE's learned baseline: the critic's own Adam
    opponents: OpponentPool | None = None  # self-play: the learner's snapshots its envs play against
    exploration: Tensor | None = None  # gSDE: the noise matrices E [rows, L, A] of the collection under way

    @property
    def local_envs(self) -> int:
        """Envs this process steps (``cfg.num_envs`` is the run's total over the ranks)."""
        return self.envs.num_envs


DISTRIBUTED_ALGOS = ("ppo", "a2c")


def build_learner(cfg: ActorCriticConfig, algo: str) -> Learner:
    """Envs, agent, optimizer and generator for a fresh run; bad input raises UsageError.

    In a DD-PPO job (:func:`advantage.distributed.join`) this is one rank's learner: its share of
    the envs, seeded by their global indices, and the same network, optimizer and generator as
    every other rank."""
    group = distributed.group()
    if group.world > 1 and algo not in DISTRIBUTED_ALGOS:
        raise UsageError(f"--distributed trains {' and '.join(DISTRIBUTED_ALGOS)}, not {algo}")
    n = distributed.local_envs(cfg.num_envs, group)
    threads = cfg.run.torch_threads or max(1, len(os.sched_getaffinity(0)) // group.local_world)
    configure_torch(threads, cfg.run.matmul_precision)
    seed_global_rngs(distributed.rank_seed(cfg.run.seed, group.rank))
    envs = training_envs(
        cfg.task,
        cfg.atari,
        n,
        cfg.run.seed,
        group.rank * n,
        rollouts=bool(cfg.rollout_steps),
        agents=cfg.agents,
    )
    n = envs.num_envs  # rows: the envs, or (multi-agent) their agents
    try:
        rows = n * group.world * cfg.rollout_steps
        if cfg.minibatch_rows > rows:
            raise UsageError(
                f"batch_size ({cfg.minibatch_rows}) is larger than a rollout of {rows} transitions "
                f"(num_envs × {agent_rows(envs)} agents × num_steps); lower it or collect more per iteration"
            )
        agent = build_agent(cfg, algo, envs.single_observation_space, envs.single_action_space, group)
        rollout = (
            new_rollout(cfg, agent, n, agent_rows(envs) > 1) if cfg.rollout_steps else None
        )  # REINFORCE: episodes
        if rollout is not None and agent.net.recurrent:  # a minibatch is whole sequences (A2C: the rollout)
            length = cfg.sequence_length
            rows = max(1, (cfg.minibatch_rows or n * cfg.rollout_steps) // length) * length
            memories.require_attention_memory(agent.net.front.memory, rows, length)
        bonus = curiosity.build(
            cfg.curiosity, cfg.net, algo, agent.layout, envs.single_action_space, n, cfg.learning_rate,
            cfg.run.seed, agent.device,
        )  # fmt: skip
    except UsageError:
        envs.close()
        raise
    optim = FlatOptimizer(agent.net, cfg.learning_rate, **cfg.optimizer_kwargs)
    critic_optim = None
    if cfg.critic_apart:  # its regression must not move π (see fit_critic)
        critic_optim = optim.part(agent.net.critic_elements(), cfg.learning_rate)
    generator = torch.Generator(device=agent.device).manual_seed(cfg.run.seed)
    reward_scale = RewardScaler(n, cfg.gamma) if cfg.norm_reward else None
    before = distributed.snapshot(running_stats(agent, reward_scale), group)
    pool = opponents_for(envs, cfg, agent)
    obs = envs.reset()
    if agent.obs_norm is not None:
        agent.obs_norm.update(obs)
    warm_up_steps = 0
    if bonus is not None:  # RND's random-policy steps; the policy's statistics are merged in them

        def settle() -> None:
            distributed.merge(running_stats(agent, reward_scale), before, group)

        obs, warm_up_steps = curiosity.warm_up(
            bonus, envs, obs, agent.prepare, cfg.curiosity.rnd_init_steps, cfg.run.seed, group, settle
        )
    carry = None
    if agent.net.recurrent:  # every env starts an episode at its first step
        carry = Carry(agent.net.initial_state(n), np.ones(n, dtype=bool))
    learner = Learner(
        cfg, agent, optim, envs, obs, reward_scale, generator, rollout, carry, group=group, curiosity=bonus,
        critic_optim=critic_optim, opponents=pool,
    )  # fmt: skip
    learner.step = warm_up_steps * cfg.num_envs  # the random policy's steps are the run's too
    # the first rollout merges the ranks' resets with it (no collective here), unless a warm-up did
    learner.stats_before = None if warm_up_steps else before
    return learner


def opponents_for(envs: Any, cfg: ActorCriticConfig, agent: Agent) -> OpponentPool | None:
    """Who a turn-based game's envs play: a fixed player, or (returned) a pool of the learner's
    snapshots, the first of them its initial parameters (:mod:`advantage.algos.selfplay`). Under
    DD-PPO every rank holds the same pool: the snapshots are of the one network, and the ratings
    settle on every rank's games."""
    if not isinstance(envs, TurnVecEnv):
        return None
    if cfg.agents.opponents in FIXED:
        envs.opponent = fixed_opponent(cfg.agents.opponents, envs.game.module)
        return None
    pool = OpponentPool(cfg.agents, agent.net, agent.prepare, agent.device, cfg.run.seed, envs.game.module)
    pool.snapshot(agent.net, 0, [])
    envs.opponent = pool
    return pool


def running_stats(agent: Agent, reward_scale: RewardScaler | None) -> list:
    """The running means/stds a rollout updates (observations, returns), which DD-PPO's ranks share."""
    stats = list(agent.obs_norm.stats.values()) if agent.obs_norm is not None else []
    return stats + ([reward_scale.stats] if reward_scale is not None else [])


def learner_checkpoint(learner: Learner, algo: str) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """(tensors, meta) of the whole training state, for an exact resume.

    A DD-PPO rank's network, optimizer and generator are every rank's; what each rank has of its
    own (its envs, their returns and memory) is gathered, in global env order, so every rank
    takes part in this call."""
    group = learner.group
    tensors = learner.agent.state_dict() | learner.optim.state_dict("optim")
    if learner.critic_optim is not None:
        tensors |= learner.critic_optim.state_dict("critic_optim")
    if learner.reward_scale is not None:
        tensors |= learner.reward_scale.state_dict("reward_scale")
        tensors["reward_scale.returns"] = group.gather(tensors["reward_scale.returns"])
    if learner.carry is not None:
        tensors["carry.state"] = group.gather(learner.carry.state)
        tensors["carry.starts"] = group.gather(torch.from_numpy(learner.carry.starts.copy()))
    if learner.curiosity is not None:
        tensors |= learner.curiosity.state_dict()
        tensors["curiosity.returns.returns"] = group.gather(tensors["curiosity.returns.returns"])
    rng_tensors, rng_meta = rng_state(learner.generator)
    tensors |= rng_tensors
    meta = {
        "algo": algo,
        "config": to_json(learner.cfg),
        "step": learner.step,
        "iteration": learner.iteration,
        "extra": learner.extra,
        "env_state": distributed.whole_env_state(group.gather_json(learner.envs.state())),
        "rng": rng_meta,
    }
    if learner.opponents is not None:
        tensors |= learner.opponents.state_dict(learner.envs.opponents)
        meta["selfplay"] = learner.opponents.meta()
    if learner.curiosity is not None and learner.curiosity.episodic is not None:
        meta["episodic"] = [
            env for part in group.gather_json(learner.curiosity.episodic.state()) for env in part
        ]
    if group.world > 1:  # each rank's global RNGs (a user env may draw from them)
        tensors["rng.ranks.torch_global"] = group.gather(rng_tensors["rng.torch_global"].unsqueeze(0))
        meta["rng_ranks"] = group.gather_json(rng_meta)
    return tensors, meta


# the schema of learner_checkpoint's meta
META = training_meta(
    extra=mapping(real),
    rng=TORCH_RNG,
    rng_ranks=optional(items(TORCH_RNG)),
    episodic=optional(items(items(items(count, 2)))),  # per env: [observation hash, visits] this episode
    selfplay=optional(
        record(pool=items(count), ratings=mapping(real), scores=mapping(items(real, 2)), rating=real)
    ),
)


def restore_learner(learner: Learner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    """Put a freshly built learner into the saved state (weights, optimizer, RNGs, envs); a DD-PPO
    rank takes its own envs' share of what :func:`learner_checkpoint` gathered."""
    group, n = learner.group, learner.local_envs
    env_state = distributed.rank_env_state(meta["env_state"], group)
    mine = slice(group.rank * n, (group.rank + 1) * n)
    learner.agent.load_state_dict(tensors)
    learner.optim.load_state_dict(tensors, "optim")
    if learner.critic_optim is not None:
        learner.critic_optim.load_state_dict(tensors, "critic_optim")
    if learner.reward_scale is not None:
        learner.reward_scale.load_state_dict(
            tensors | {"reward_scale.returns": tensors["reward_scale.returns"][mine]}, "reward_scale"
        )
    if learner.carry is not None:
        learner.carry.state.copy_(tensors["carry.state"][mine])
        learner.carry.starts = tensors["carry.starts"][mine].numpy().copy()
    if learner.curiosity is not None:
        learner.curiosity.load_state_dict(
            tensors | {"curiosity.returns.returns": tensors["curiosity.returns.returns"][mine]}
        )
        if learner.curiosity.episodic is not None:
            if "episodic" not in meta:
                raise CheckpointError(
                    "checkpoint lacks the episodic counts its config's intrinsic bonus needs"
                )
            learner.curiosity.episodic.restore(meta["episodic"][mine])
    learner.stats_before = None  # every rank loaded the same statistics
    if group.world > 1:
        # a copy: set_rng_state reads a row view of the gathered states from its storage start
        own = tensors | {"rng.torch_global": tensors["rng.ranks.torch_global"][group.rank].clone()}
        restore_rng(learner.generator, own, meta["rng_ranks"][group.rank])
    else:
        restore_rng(learner.generator, tensors, meta["rng"])
    learner.step = int(meta["step"])
    learner.iteration = int(meta["iteration"])
    learner.extra = dict(meta["extra"])
    if learner.opponents is not None:
        if "selfplay" not in meta:
            raise CheckpointError("checkpoint lacks the self-play pool its config's opponents need")
        playing = [int(env.get("opponent", 0)) for env in env_state["envs"]]
        learner.opponents.load(tensors, meta["selfplay"], playing)
    learner.obs = learner.envs.restore(env_state)


def load_agent(cfg: ActorCriticConfig, tensors: dict[str, Tensor], algo: str) -> Agent:
    """The trained agent of a checkpoint, for evaluation and prediction (no optimizer, no envs)."""
    observation_space, action_space = env_spaces(env_maker(cfg.task, cfg.atari, agents=cfg.agents))
    agent = build_agent(cfg, algo, observation_space, action_space)
    agent.load_state_dict(tensors)
    agent.net.eval()
    return agent


# ---------------------------------------------------------------------------------------
# The steps of one on-policy iteration, shared by the algorithms' train() loops.


def new_rollout(
    cfg: ActorCriticConfig, agent: Agent, num_envs: int | None = None, agents: bool = False
) -> Rollout:
    """The T × N storage; N is ``cfg.num_envs`` unless this is one rank's share or a multi-agent
    env's rows (``num_envs``); ``agents``: the rows are agents, whose ``acting`` flags are kept."""
    dist = agent.net.dist
    return Rollout.empty(
        cfg.rollout_steps,
        num_envs or cfg.num_envs,
        agent.layout,
        dist.action_shape,
        dist.action_dtype,
        dist.param_dim,
        agent.net.front.memory.state_shape if agent.net.recurrent else None,
        agent.net.value_heads,
        cfg.sequence_length,  # the state is read where a sequence begins
        agents,
    )


def start_iteration(learner: Learner) -> float:
    """Count the iteration; returns the fraction of the run still ahead (1 → 1/iterations), by
    steps where DD-PPO's preemption has made rollouts shorter (and iterations more) than planned."""
    learner.iteration += 1
    cfg = learner.cfg
    iterations = math.ceil(cfg.run.total_steps / (cfg.num_envs * cfg.rollout_steps))
    return max(1.0 - (learner.iteration - 1) / iterations, 1.0 - learner.step / cfg.run.total_steps)


def explore(learner: Learner, rows: int) -> Callable[[int], None] | None:
    """gSDE (``use_sde``): draw the noise matrices E of a collection's ``rows`` (every rank's, where
    DD-PPO spreads them) into ``learner.exploration``; returns the policy's ``begin_step``, which
    draws them anew every ``sde_sample_freq`` steps (None: held for the whole collection, as
    SB3's PPO does by default). Drawn at each collection's start from the learner's generator, E
    is never in a checkpoint: a resumed run draws the same ones."""
    cfg = learner.cfg
    if not cfg.use_sde:
        return None
    dist = learner.agent.net.dist

    def draw() -> None:
        learner.exploration = dist.exploration_matrices(rows, learner.generator)

    draw()
    if cfg.sde_sample_freq < 0:
        return None
    return lambda t: draw() if t and t % cfg.sde_sample_freq == 0 else None


def collect_rollout(learner: Learner, rollout: Rollout) -> tuple[Rollout, EpisodeStats]:
    """COLLECT: fill ``rollout`` with the current policy, without autograd bookkeeping; returns the
    rows filled (all of them, unless DD-PPO's preemption cut this rank's rollout short) and the
    episodes that ended."""
    agent, group, cfg = learner.agent, learner.group, learner.cfg
    rows = group.rows(learner.local_envs)  # DD-PPO: the noise of every rank's envs, this rank's rows
    envs = learner.local_envs
    stats = running_stats(agent, learner.reward_scale)
    before = learner.stats_before or distributed.snapshot(stats, group)
    t = rollout.num_steps
    every = cfg.sequence_length if agent.recurrent else 1  # sequences stay whole
    least = math.ceil(cfg.min_rollout * t)
    keep_going = group.preemption(learner.iteration, t, cfg.sync_frac, least, every)
    unwhiten = agent.value_norm.denormalize if agent.value_norm is not None else None

    def act(obs: Tree, recurrence: Recurrence | None = None, envs_rows: slice | None = None) -> tuple:
        out = agent.net.act(
            obs,
            learner.generator,
            recurrence=recurrence,
            rows=Rows.within(rows, envs_rows, envs),
            exploration=learner.exploration,
        )
        return out if unwhiten is None else (out[0], out[1], unwhiten(out[2]), out[3])

    def value(obs: Tree, *recurrence: Recurrence) -> Tensor:
        return (
            agent.net.value(obs, *recurrence)
            if unwhiten is None
            else unwhiten(agent.net.value(obs, *recurrence))
        )

    with torch.inference_mode():  # the rollout holds V itself, never the whitened value a critic learns
        begin_step = explore(learner, rows.total if rows is not None else envs)
        policy = Policy(act, agent.to_env, value, agent.prepare, agent.device, learner.carry, begin_step)
        learner.obs, episodes, steps = collect(
            learner.envs, policy, rollout, learner.obs, learner.reward_scale, keep_going
        )
    distributed.merge(stats, before, group)
    learner.stats_before = None
    learner.collected = group.collected(steps, learner.generator)
    learner.step += sum(learner.collected) * rollout.num_envs // agent_rows(learner.envs)  # env steps
    return rollout.head(steps), episodes


@torch.no_grad()
def estimate_advantages(
    rollout: Rollout, cfg: ActorCriticConfig, bonus: curiosity.Bonus | None = None
) -> tuple[Tensor, Tensor]:
    """ADVANTAGE: GAE(γ, λ) advantages and TD(λ) returns; truncation bootstrapped, termination not.

    With a curiosity ``bonus``: the intrinsic rewards' GAE too, on the second value head, with
    ``int_gamma`` and no cut at episode ends (a stream that never ends, Burda et al. 2018 §2.3);
    the advantages add as ext_coef Â_ext + int_coef Â_int, the returns are ``[T, N, 2]``."""
    if bonus is None:
        return gae(
            rollout.rewards,
            rollout.values,
            rollout.next_values,
            rollout.terminated,
            rollout.truncated,
            cfg.gamma,
            cfg.gae_lambda,
        )
    ext_adv, ext_ret = gae(
        rollout.rewards,
        rollout.values[..., 0],
        rollout.next_values[..., 0],
        rollout.terminated,
        rollout.truncated,
        cfg.gamma,
        cfg.gae_lambda,
    )
    never = torch.zeros_like(rollout.terminated)
    int_adv, int_ret = gae(
        bonus.rewards,
        rollout.values[..., 1],
        rollout.next_values[..., 1],
        never,
        never,
        cfg.curiosity.int_gamma,
        cfg.gae_lambda,
    )
    bonus.stats |= {"return_ext": float(ext_ret.mean()), "return_int": float(int_ret.mean())}
    return cfg.curiosity.ext_coef * ext_adv + cfg.curiosity.int_coef * int_adv, torch.stack(
        [ext_ret, int_ret], -1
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
    """Stop on a non-finite loss (before it reaches a checkpoint), log, checkpoint.

    DD-PPO's ranks log the means of their statistics and every rank's episodes (rank 0 writes
    them), and stop and checkpoint together when any rank asks to (a Ctrl-C or SIGTERM)."""
    group = learner.group
    values, targets = rollout.values, returns
    if values.dim() == 3:  # with a curiosity bonus: the task's own return
        values, targets = values[..., 0], targets[..., 0]
    values, targets = values.flatten(), targets.flatten()
    if rollout.acting is not None:  # the agents' transitions, not their idle rows
        values, targets = values[rollout.acting.flatten()], targets[rollout.acting.flatten()]
    stats["explained_variance"] = explained_variance(values, targets)
    pool = learner.opponents
    if pool is not None:  # self-play: the games' results rate the players; the learner joins the pool
        pool.settle(group)
        if pool.due(learner.iteration):
            pool.snapshot(learner.agent.net, learner.iteration, learner.envs.opponents)
        stats |= pool.stats()
    due = run.checkpoint_due(learner.step)
    if group.world > 1:
        stats |= record_cuts(learner)
        stats, (run.stop_agreed, due) = group.mean_stats(stats, (run.stop_requested, due))
        run.stop_requested |= run.stop_agreed
        every = EpisodeStats()
        for share in group.gather_json([episodes.returns, episodes.lengths, episodes.metrics]):
            every.extend(EpisodeStats(*share))  # every rank's episodes
        episodes = every
    # (explained variance is a diagnostic, undefined — NaN — when the returns do not vary, as a
    # 5-step rollout of one env sometimes gives; only the losses stop a run)
    if not all(math.isfinite(v) for k, v in stats.items() if k != "explained_variance"):
        raise TrainingError(
            f"non-finite loss at iteration {learner.iteration} (step {learner.step}); "
            "lower learning_rate or turn on norm_obs / norm_reward"
        )
    run.log(learner.step, stats, episodes)
    if due:
        payload = learner_checkpoint(learner, algo)  # every rank takes part; rank 0 writes
        run.checkpoint(learner.step, lambda: payload)


def record_cuts(learner: Learner) -> dict[str, float]:
    """DD-PPO's preemption in this iteration: the fraction of the rollouts collected and the ranks
    cut short (logged), and per rank, in ``learner.extra``, how often it was cut and the steps
    it lost (``cuts.rankR``, ``cut_steps.rankR``: saved in checkpoints)."""
    t = learner.rollout.num_steps
    for r, steps in enumerate(learner.collected):
        if steps < t:
            learner.extra[f"cuts.rank{r}"] = learner.extra.get(f"cuts.rank{r}", 0) + 1
            learner.extra[f"cut_steps.rank{r}"] = learner.extra.get(f"cut_steps.rank{r}", 0) + t - steps
    return {
        "collected_frac": sum(learner.collected) / (t * len(learner.collected)),
        "cut_ranks": sum(steps < t for steps in learner.collected),
    }


def finish(learner: Learner, run: Run, algo: str) -> None:
    """The run's final checkpoint and learning curve (every DD-PPO rank takes part)."""
    payload = learner_checkpoint(learner, algo) if learner.group.world > 1 else None
    run.finish(learner.step, lambda: payload or learner_checkpoint(learner, algo))


@dataclass
class Batch:
    """A rollout's transitions with the old policy's numbers and the targets, on the update's device.

    Feed-forward policies: every field is flat ``[B, ...]`` (time and env in one axis) and a
    minibatch is any set of rows. Recurrent ones: the rollout is cut into sequences of ``seq_len``
    steps, ``[L, S]`` with S = (T / L) · N; ``obs`` leaves stay ``[L, S, ...]``, the other fields
    are flat ``[L·S, ...]`` in time-major order (row l·S + s), ``recurrence`` holds each sequence's
    stored initial state and its episode starts, and a minibatch is a set of whole sequences.

    A DD-PPO rank's minibatch is its part of one spread over the ranks (:func:`minibatches`):
    ``whole`` is then the transitions of the whole minibatch and ``adv_moments`` their
    advantages' mean and std, which the loss uses instead of its own rows'.
    """

    obs: Tree
    actions: Tensor
    log_prob_old: Tensor
    values_old: Tensor
    params_old: Tensor
    advantages: Tensor
    returns: Tensor
    recurrence: Recurrence | None = None
    whole: int = 0  # transitions of the minibatch over all ranks (0: this batch is all of it)
    adv_moments: tuple[Tensor, Tensor] | None = None  # (mean, std) of the whole minibatch's Â
    # [B] 1 where the row's agent acted, 0 where it was idle (multi-agent rows kept in place:
    # sequences, or a DD-PPO rank's); None: every row is a transition
    weights: Tensor | None = None

    @classmethod
    def of(
        cls,
        rollout: Rollout,
        advantages: Tensor,
        returns: Tensor,
        device: torch.device,
        seq_len: int = 0,
        keep_rows: bool = False,
    ) -> Batch:
        """The rollout laid out for the update, on the device the update runs on.

        Idle agent rows (:attr:`Rollout.acting`) are left out of a feed-forward batch; they stay, with
        weight 0, in a recurrent one (its sequences are whole) and where ``keep_rows``: PPO and A2C,
        whose minibatches DD-PPO deals by row, and which so train alike on one process or many (the
        MAPPO paper's "active masks")."""
        t, n = rollout.num_steps, rollout.num_envs
        idle = rollout.acting is not None and not bool(rollout.acting.all())
        drop = idle and not keep_rows and rollout.states is None  # else weighed out
        if rollout.states is None:
            keep = rollout.acting.flatten().nonzero().squeeze(1) if drop else None

            def flat(x: Tensor) -> Tensor:
                x = x.reshape(t * n, *x.shape[2:])
                return (x if keep is None else x[keep]).to(device)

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

            if rollout.state_every != length:
                raise ValueError(f"the rollout kept states every {rollout.state_every} steps, not {length}")
            first = rollout.states.reshape(chunks * n, *rollout.states.shape[2:])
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
            weights=flat(rollout.acting.float()) if idle and not drop else None,
        )

    @property
    def size(self) -> int:
        """Transitions."""
        return self.actions.shape[0]

    @property
    def units(self) -> int:
        """What a minibatch is drawn from: transitions, or whole sequences."""
        return self.size if self.recurrence is None else self.recurrence.starts.shape[1]

    @property
    def unit_length(self) -> int:
        """Transitions per unit: 1, or the sequences' length."""
        return 1 if self.recurrence is None else self.recurrence.starts.shape[0]

    @property
    def share(self) -> float:
        """This rank's fraction of the whole minibatch: its loss terms' weight in the mean."""
        return self.size / self.whole if self.whole else 1.0

    def mean(self, x: Tensor) -> Tensor:
        """Ê over the (whole) minibatch of per-transition terms ``x`` ``[B]`` (``[B, H]``: the sum of
        the H columns' means). Under DD-PPO it divides by the whole minibatch's transitions, so that
        a rank's loss is its share, and the ranks' gradients sum to the whole minibatch's. Idle agent
        rows (``weights`` 0) are no transitions: they count in neither sum."""
        if self.weights is None:
            return x.sum() / (self.whole or self.size)
        w = self.weights if x.dim() == 1 else self.weights.unsqueeze(-1)
        return (x * w).sum() / (self.whole or self.weights.sum().clamp(min=1))

    def moments(self) -> tuple[Tensor, Tensor]:
        """(mean, std) of this batch's advantages, over its transitions (not its idle rows)."""
        adv, w = self.advantages, self.weights
        if w is None:
            return adv.mean(), adv.std()
        count = w.sum()
        mean = (adv * w).sum() / count.clamp(min=1)
        return mean, (((adv - mean).square() * w).sum() / (count - 1).clamp(min=1)).sqrt()

    def normalized_advantages(self) -> Tensor:
        """Â normalized to mean 0 and std 1 over the (whole) minibatch."""
        adv = self.advantages
        if self.adv_moments is not None:
            mean, std = self.adv_moments
            return (adv - mean) / (std + 1e-8)
        if self.size < 2:
            return adv
        mean, std = self.moments()
        return (adv - mean) / (std + 1e-8)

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
            weights = None if self.weights is None else self.weights[idx]
            return Batch(tree.index(self.obs, idx), *(f[idx] for f in fields), weights=weights)
        length, s = self.recurrence.starts.shape

        def columns(x: Tensor) -> Tensor:
            return x.reshape(length, s, *x.shape[1:])[:, idx].reshape(length * len(idx), *x.shape[1:])

        recurrence = Recurrence(self.recurrence.state[idx], self.recurrence.starts[:, idx])
        weights = None if self.weights is None else columns(self.weights)
        return Batch(
            tree.index(self.obs, (slice(None), idx)),
            *(columns(f) for f in fields),
            recurrence,
            weights=weights,
        )


def minibatches(learner: Learner, batch: Batch, per_minibatch: int, norm_adv: bool) -> Iterator[Batch]:
    """One epoch of shuffled minibatches of ``per_minibatch`` units (transitions or sequences).

    Under DD-PPO (:func:`advantage.distributed.deal`) each rank's part of a minibatch carries the
    whole minibatch's size and (``norm_adv``) advantage mean and std, summed over the ranks in one
    all-reduce per epoch.
    """
    group, device, length = learner.group, batch.actions.device, batch.unit_length
    chunks = [steps // length for steps in learner.collected]  # DD-PPO: each rank's units per env
    slots = distributed.deal(group, learner.generator, batch.units, per_minibatch, learner.local_envs, chunks)
    if group.world == 1:
        if slots.count == 1:
            # one minibatch of every unit (rl-zoo's CartPole PPO: 20 epochs of the whole rollout):
            # its order changes only the sums' rounding, so it is the batch itself, with its
            # advantages' moments taken once for every epoch (the permutation is still drawn, so
            # that the generator goes on as it does under DD-PPO's deal)
            if norm_adv and batch.adv_moments is None and batch.size > 1:
                batch.adv_moments = batch.moments()
            yield batch
            return
        for j in range(slots.count):
            yield batch.select(slots.own(j))
        return
    of, mine, local = slots.slot_minibatch(), slots.mine, slots.local
    sizes = torch.zeros(slots.count, dtype=torch.float64, device=device).index_add_(
        0, of, slots.real.double()
    )
    sizes *= length
    weights = None if batch.weights is None else batch.weights.double().reshape(length, -1)
    moments = None
    if norm_adv or weights is not None:
        # the minibatches' advantage sums and (with idle agent rows) their transitions, over the ranks
        adv = batch.advantages.double().reshape(length, -1)  # [L, units]: time-major rows
        if weights is not None:
            adv = adv * weights
        sums = torch.zeros(3, slots.count, dtype=torch.float64, device=device)
        sums[0].index_add_(0, of[mine], adv.sum(0)[local[mine]])
        sums[1].index_add_(0, of[mine], adv.square().sum(0)[local[mine]])  # (w² = w)
        if weights is not None:
            sums[2].index_add_(0, of[mine], weights.sum(0)[local[mine]])
        group.sum_(sums)
        if weights is not None:
            sizes = sums[2]
    if norm_adv:
        mean = sums[0] / sizes.clamp(min=1)
        std = ((sums[1] - sizes * mean.square()) / (sizes - 1).clamp(min=1)).clamp(min=0).sqrt()
        moments = (mean.float(), std.float())
    for j in range(slots.count):
        if sizes[j] == 0:  # every unit of it fell past a cut-off rollout's end (every rank skips it)
            continue
        mb = batch.select(slots.own(j))
        mb.whole = int(sizes[j])
        mb.adv_moments = None if moments is None else (moments[0][j], moments[1][j])
        yield mb


def whole_batch(learner: Learner, batch: Batch, norm_adv: bool) -> Batch:
    """The rollout as one minibatch (A2C); under DD-PPO, this rank's part of all ranks' rollouts,
    with their size and (``norm_adv``) advantage mean and std: one all-reduce."""
    group = learner.group
    if group.world == 1:
        return batch
    adv, w = batch.advantages.double(), batch.weights
    count = torch.tensor(float(batch.size), dtype=torch.float64, device=adv.device)
    if w is not None:  # idle agent rows are no transitions
        adv, count = adv * w.double(), w.double().sum()
    sums = torch.stack([count, adv.sum(), adv.square().sum()])
    group.sum_(sums)
    batch.whole = int(sums[0])
    if norm_adv:
        mean = sums[1] / sums[0]
        std = ((sums[2] - sums[0] * mean.square()) / (sums[0] - 1).clamp(min=1)).clamp(min=0).sqrt()
        batch.adv_moments = (mean.float(), std.float())
    return batch


def fit_critic(learner: Learner, rows: int, value_loss: Callable[[Tensor], Tensor]) -> float:
    """Regress V_φ on the returns: minibatch Adam on ``value_loss(idx)`` (the algorithm's
    Ê[(V − R)²] on those of the ``rows`` rows); returns the mean loss.

    ``critic_epochs`` passes in shuffled minibatches of ``critic_batch_size``, with the critic's
    own optimizer where the learner has one (REINFORCE). The gradient reaches only the critic's
    tower (and its own encoder: NPG and TRPO keep ``share_encoder`` off), so the policy is left
    as it is.
    """
    cfg, optim = learner.cfg, learner.critic_optim or learner.optim
    total = torch.zeros(())
    count = 0
    for _ in range(cfg.critic_epochs):
        for idx in torch.randperm(rows, generator=learner.generator, device=learner.agent.device).split(
            cfg.critic_batch_size
        ):
            loss = value_loss(idx)
            gradient_step(optim, loss)
            total += loss.detach()
            count += 1
    return float(total / count)
