"""PettingZoo environments as vector envs whose rows are agents.

A PettingZoo module (``mpe2.simple_spread_v3``, ``pettingzoo.sisl.pursuit_v5``) is named by its
import path; its ``parallel_env`` is made (and where that is PettingZoo's conversion of an AEC env,
stepped as the conversion steps it, without its overhead: :class:`DirectParallel`). N copies of a
game of A agents are stepped as N·A rows, row ``i·A + j`` being agent j (in ``possible_agents``
order) of copy i, so every on-policy collector, loss and checkpoint of the library sees what it
sees for N·A single-agent envs: one policy shared by all agents (IPPO with parameter sharing,
de Witt et al. 2020), optionally told which agent it plays (``agent_id``: the agent's index as a
one-hot input). Or a policy per agent type or per agent (``policies``): each row's observation
then says whose it is (``group``), and types that observe different spaces read each its own key
of ``groups``, zeros in the others' (:func:`advantage.nets.policy._grouped_front` gives each
policy its own encoders and towers).

Episode ends are handled as :class:`~advantage.envs.vec.VecEnv` handles them: a copy whose agents
have all finished is reset within the step, from its own seed, and the real final observations
come back. An agent that finishes before its copy does (a pursuer caught, a walker fallen) ends
its row's episode there; until the copy resets, the row is not acting (:attr:`acting` is False),
and the collector keeps it out of the loss (:attr:`advantage.core.rollout.Rollout.acting`): no
fake transition is ever trained on. Such a row reports ``terminated`` at each of its idle steps, so
that nothing bootstraps across them and a memory starts afresh with the agent's next episode.

A copy's state is (its episode seed, every agent's actions since the reset), saved as JSON and
replayed on resume, as for single-agent envs. The finished episodes' statistics are per copy:
its return is the mean of its agents' returns (for a cooperative task with a shared reward, the
team's return per agent, the figure the MAPPO paper reports), its length the copy's steps; with
several policies, each one's agents' mean return too (``return_adversary``).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.core import tree
from advantage.core.episodes import EpisodeStats
from advantage.core.parts import hp
from advantage.core.spaces import CRITIC_KEY, GROUP_KEY, GROUPS_KEY, MASK_KEY, ObsLayout
from advantage.envs.selfplay import FIXED, TurnGame, import_pettingzoo, make_pettingzoo
from advantage.envs.vec import ActionLog, checksum, ended_early, episode_seed, replay_state, saved_histories
from advantage.errors import TrainingError, UsageError, one_line

AGENT_KEY = "agent"  # the observation key of the agent's index (agent_id)
CRITICS = ("local", "state", "joint", "agent_state")
POLICIES = ("shared", "type", "agent")
POOL_RULES = ("latest", "uniform", "prioritized")  # self-play's draws from the learner's snapshots
# PettingZoo's AEC wrappers that pass an action in its space, and every read, to the env unchanged
PASSIVE_WRAPPERS = ("OrderEnforcingWrapper", "AssertOutOfBoundsWrapper", "ClipOutOfBoundsWrapper")


@dataclass
class AgentsPart:
    """How the agents of a multi-agent (PettingZoo) env are seen by the policy."""

    agent_id: bool = hp(
        False,
        "PettingZoo envs: each agent's index is an input of the shared policy (a one-hot 'agent' "
        "observation key), so that agents with the same observations may act apart",
    )
    critic: str = hp(
        "local",
        "what the critic reads: local (the agent's observation, as the actor: IPPO) | state (the env's "
        "global state()) | joint (every agent's observation) | agent_state (the state and the agent's "
        "own observation); all but local are MAPPO's centralized critic, with its own encoder",
    )

    policies: str = hp(
        "shared",
        "PettingZoo envs: shared (one policy for every agent) | type (one per agent type, the name "
        "before its _index: adversary_0 and adversary_1 share one, agent_0 another) | agent (one per "
        "agent); each policy has its own encoders, memory and towers",
    )
    opponents: str = hp(
        "latest",
        "turn-based games (self-play): the opponent of each episode, drawn from the pool of the "
        "learner's snapshots: latest | uniform | prioritized (by the learner's losses to it) | or a "
        "fixed player: random | minimax (connect four)",
    )
    mix: str = hp(
        "",
        "self-play: fixed players that take a share of the games, the rest drawn from the pool, e.g. "
        "random:0.2 or random:0.1,minimax:0.1 (games off the pool's path keep the learner robust)",
    )
    pool_size: int = hp(10, "self-play: the learner's snapshots kept as opponents")
    snapshot_every: int = hp(10, "self-play: iterations between the learner's snapshots")
    eval_opponent: str = hp(
        "random",
        "turn-based games: whom evaluation plays, random | minimax, or several comma-separated "
        "(random,minimax: the first's results as win/draw/loss, the others' as minimax_win, ...)",
    )

    def __post_init__(self) -> None:
        if self.critic not in CRITICS:
            raise UsageError(f"critic must be one of {', '.join(CRITICS)}, got '{self.critic}'")
        if self.policies not in POLICIES:
            raise UsageError(f"policies must be one of {', '.join(POLICIES)}, got '{self.policies}'")
        if self.opponents not in (*POOL_RULES, *FIXED):
            raise UsageError(
                f"opponents must be one of {', '.join((*POOL_RULES, *FIXED))}, got '{self.opponents}'"
            )
        named = self.eval_opponents
        if not named or any(name not in FIXED for name in named) or len(set(named)) < len(named):
            raise UsageError(
                f"eval_opponent must be one of {', '.join(FIXED)} (or several, comma-separated, each once), "
                f"got '{self.eval_opponent}'"
            )
        if self.pool_size < 1 or self.snapshot_every < 1:
            raise UsageError("pool_size and snapshot_every must be at least 1")
        shares = self.shares
        if shares and self.opponents in FIXED:
            raise UsageError(
                f"mix shares the games of a pool of snapshots; opponents={self.opponents} is one fixed "
                "player already: set opponents to latest, uniform or prioritized, or leave mix empty"
            )
        if sum(shares.values()) >= 1.0:
            raise UsageError(f"mix's shares sum to {sum(shares.values()):g}; leave the pool some games (< 1)")

    @property
    def eval_opponents(self) -> list[str]:
        """``eval_opponent`` parsed: whom evaluation plays, the first the main result."""
        return [name.strip() for name in self.eval_opponent.split(",") if name.strip()]

    @property
    def shares(self) -> dict[str, float]:
        """``mix`` parsed: each fixed player's share of the games."""
        out: dict[str, float] = {}
        for item in filter(None, (part.strip() for part in self.mix.split(","))):
            name, _, share = item.partition(":")
            try:
                value = float(share)
            except ValueError:
                value = float("nan")
            if name not in FIXED or not 0.0 < value <= 1.0 or name in out:
                raise UsageError(
                    f"mix takes NAME:SHARE items, NAME one of {', '.join(FIXED)} (each once) and SHARE in "
                    f"(0, 1], e.g. random:0.2; got '{item}'"
                )
            out[name] = value
        return out


def is_module_name(name: str) -> bool:
    """Whether ``name`` names a PettingZoo module (``package.module``: dotted identifiers, no colon)."""
    parts = name.split(".")
    return ":" not in name and len(parts) > 1 and all(p.isidentifier() and p.isascii() for p in parts)


def _raise_env(exc: Exception, name: str, call: str) -> TrainingError:
    return TrainingError(
        f"the PettingZoo env '{name}' raised {type(exc).__name__} in {call}: {one_line(exc, 200)}"
    )


def pettingzoo_maker(
    module: str, kwargs: dict[str, Any], max_episode_steps: int | None, part: AgentsPart
) -> PettingZoo | TurnGame:
    """The maker of a PettingZoo module's envs, checked: its ``parallel_env`` (:class:`PettingZoo`:
    every agent a row), else its ``env`` of two players taking turns (:class:`TurnGame`: played
    from one seat, against an opponent). Raises UsageError."""
    mod = import_pettingzoo(module)
    if callable(getattr(mod, "parallel_env", None)):
        return PettingZoo.of(module, kwargs, max_episode_steps, part)
    if not callable(getattr(mod, "env", None)):
        raise UsageError(
            f"module '{module}' has neither parallel_env() nor env(); name a PettingZoo environment module "
            "such as mpe2.simple_spread_v3 or pettingzoo.classic.connect_four_v3"
        )
    if max_episode_steps is not None:
        raise UsageError(
            f"'{module}' is a turn-based game, which ends by its rules: leave max_episode_steps unset"
        )
    game = TurnGame(module, dict(kwargs), part.eval_opponents[0])
    game.check()
    return game


class DirectParallel:
    """An AEC env that PettingZoo's ``parallel_wrapper_fn`` made parallel (MPE's, SISL's), stepped
    as that conversion (``aec_to_parallel_wrapper``) steps it, on the raw env.

    The conversion asks the AEC env for each agent's observation through ``last()`` before its
    move and discards it, and every attribute it reads passes the env's wrappers: on MPE's Spread,
    half of each step. Here each agent moves, the rewards are summed after every move, and the
    observations are read once at the end, as the conversion does; an action in its agent's space
    goes to the raw env, which the wrappers made (:data:`PASSIVE_WRAPPERS`) pass unchanged, and
    any other goes through them, to be refused or clipped as before. ``observe()`` is taken to
    change nothing, as the AEC API has it. Tested transition for transition against the
    conversion (``tests/envs/test_multiagent.py``)."""

    def __init__(self, wrapped: Any, raw: Any) -> None:
        self.wrapped, self.raw = wrapped, raw
        self.possible_agents = list(raw.possible_agents)
        self.metadata = wrapped.metadata
        self.render_mode = getattr(wrapped, "render_mode", None)
        self.agents: list[str] = []
        self._spaces = {a: raw.action_space(a) for a in self.possible_agents}

    def observation_space(self, agent: str) -> gym.Space:
        return self.raw.observation_space(agent)

    def action_space(self, agent: str) -> gym.Space:
        return self._spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.wrapped.reset(seed=seed, options=options)  # through the wrappers: they count resets
        raw = self.raw
        self.agents = raw.agents[:]
        obs = {a: raw.observe(a) for a in raw.agents if not (raw.terminations[a] or raw.truncations[a])}
        return obs, dict(**raw.infos)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        raw = self.raw
        rewards: dict[str, float] = defaultdict(int)
        for agent in raw.agents:
            if agent != raw.agent_selection:
                raise AssertionError(
                    f"expected agent {agent}, got agent {raw.agent_selection}: PettingZoo's parallel "
                    "conversion expects the agents to act in a cycle and to finish only at its end"
                )
            action = actions[agent]
            if self._spaces[agent].contains(action):
                raw.step(action)
            else:
                self.wrapped.step(action)
            for other in raw.agents:
                rewards[other] += raw.rewards[other]
        terminations, truncations = dict(**raw.terminations), dict(**raw.truncations)
        infos = dict(**raw.infos)
        obs = {a: raw.observe(a) for a in raw.agents}
        while raw.agents and (raw.terminations[raw.agent_selection] or raw.truncations[raw.agent_selection]):
            self.wrapped.step(None)
        self.agents = raw.agents
        return obs, rewards, terminations, truncations, infos

    def render(self) -> Any:
        return self.wrapped.render()

    def state(self) -> np.ndarray:
        return self.wrapped.state()

    def close(self) -> None:
        self.wrapped.close()


def direct(env: Any) -> Any:
    """``env`` stepped as :class:`DirectParallel` where it is PettingZoo's conversion of an AEC
    env whose wrappers are all :data:`PASSIVE_WRAPPERS`; else ``env`` itself."""
    from pettingzoo.utils import wrappers  # the [multiagent] extra, imported only for its envs
    from pettingzoo.utils.conversions import aec_to_parallel_wrapper  # the [multiagent] extra

    if type(env) is not aec_to_parallel_wrapper:
        return env
    passive = tuple(getattr(wrappers, name) for name in PASSIVE_WRAPPERS)
    inner = env.aec_env
    while isinstance(inner, wrappers.BaseWrapper):
        if type(inner) not in passive:
            return env
        inner = inner.env
    return DirectParallel(env.aec_env, inner)


def agent_type(agent: str) -> str:
    """An agent's type: its name less a trailing ``_index`` (PettingZoo's names: ``adversary_0``)."""
    head, sep, tail = agent.rpartition("_")
    return head if sep and head and tail.isdigit() else agent


def _zeros(space: gym.Space) -> Any:
    """An all-zero observation of ``space``: the part of a row that another group observes."""
    if isinstance(space, gym.spaces.Dict):
        return {k: _zeros(v) for k, v in space.spaces.items()}
    if isinstance(space, gym.spaces.Tuple):
        return tuple(_zeros(v) for v in space.spaces)
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start)
    if isinstance(space, gym.spaces.MultiDiscrete):
        return np.array(space.start, copy=True)
    if isinstance(space, gym.spaces.Text):
        return ""
    return np.zeros(space.shape, dtype=space.dtype)


@dataclass(frozen=True)
class PettingZoo:
    """How to make the envs of a PettingZoo module: ``parallel_env(**kwargs)``, N copies stepped
    as agent rows by :meth:`vector`. Plain data, like :class:`~advantage.envs.make.GymMaker`."""

    module: str
    kwargs: dict[str, Any]
    max_episode_steps: int | None
    agent_id: bool
    critic: str = "local"
    policies: str = "shared"

    @classmethod
    def of(
        cls, module: str, kwargs: dict[str, Any], max_episode_steps: int | None, part: AgentsPart
    ) -> PettingZoo:
        """The maker of ``module``, checked: it imports, has ``parallel_env``, makes an env with
        ``kwargs``, its agents act alike, and the agents of each policy observe alike. Raises
        UsageError."""
        maker = cls(module, dict(kwargs), max_episode_steps, part.agent_id, part.critic, part.policies)
        env = maker.parallel()
        try:
            maker._check(env)
            maker.row_space(env)
        finally:
            env.close()
        return maker

    def parallel(self) -> Any:
        """One PettingZoo ``ParallelEnv`` of the module."""
        return make_pettingzoo(self.module, "parallel_env", self.kwargs)

    def policy_names(self) -> list[str]:
        """The policies' names (:meth:`groups`), in the order of their towers."""
        env = self.parallel()
        try:
            return self.groups(list(env.possible_agents))[0]
        finally:
            env.close()

    def groups(self, agents: list[str]) -> tuple[list[str], list[int]]:
        """(the policies' names, sorted; each agent's policy): one for all agents (``shared``), one
        per agent type, or one per agent."""
        if self.policies == "shared":
            keys = ["shared"] * len(agents)
        else:
            keys = [agent_type(a) if self.policies == "type" else a for a in agents]
        names = sorted(set(keys))
        return names, [names.index(k) for k in keys]

    def _check(self, env: Any) -> None:
        agents = list(env.possible_agents)
        if not agents:
            raise UsageError(f"PettingZoo env '{self.module}' has no agents")
        self.action_sizes(env)  # agents that act apart: Discrete of different sizes, or an error
        names, index = self.groups(agents)
        first: dict[int, str] = {}
        for j, agent in enumerate(agents):
            seen = first.setdefault(index[j], agent)
            if env.observation_space(agent) == env.observation_space(seen):
                continue
            shared = self.policies == "shared"
            fix = "policies=type (a policy per agent type) or policies=agent" if shared else "policies=agent"
            who = "one policy shared by all agents" if shared else "the policy of a type"
            raise UsageError(
                f"the agents of '{self.module}' observe different spaces ({seen}: "
                f"{one_line(env.observation_space(seen), 60)}, {agent}: "
                f"{one_line(env.observation_space(agent), 60)}), and "
                f"{who} reads one; set {fix}"
            )

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        """(observation space, action space) of one row: one agent, as the policy sees it."""
        env = self.parallel()
        try:
            return self.row_space(env), self.row_action_space(env)
        finally:
            env.close()

    def action_sizes(self, env: Any) -> list[int] | None:
        """Each agent's number of actions where they act in Discrete spaces of different sizes
        (MPE's speaker 3, listener 5), which the rows pad to the largest and mask; None where all
        act alike. UsageError for other spaces that differ."""
        agents = list(env.possible_agents)
        actions = [env.action_space(a) for a in agents]
        if all(space == actions[0] for space in actions):
            return None
        if all(isinstance(space, gym.spaces.Discrete) and space.start == 0 for space in actions):
            return [int(space.n) for space in actions]
        other = next(j for j, space in enumerate(actions) if space != actions[0])
        raise UsageError(
            f"the agents of '{self.module}' act in different spaces ({agents[0]}: "
            f"{one_line(actions[0], 60)}, {agents[other]}: {one_line(actions[other], 60)}); advantage "
            "stores one action per agent row, and pads only Discrete actions of different sizes (to the "
            "largest, masked): train an env whose agents act alike or in Discrete spaces"
        )

    def row_action_space(self, env: Any) -> gym.Space:
        """A row's action space: the agents', or the largest of their Discrete ones."""
        sizes = self.action_sizes(env)
        return env.action_space(env.possible_agents[0]) if sizes is None else gym.spaces.Discrete(max(sizes))

    def row_space(self, env: Any) -> gym.Space:
        """An agent's observation space, with its index when ``agent_id`` is on, its policy's index
        (``group``) when there are several, and the critic's own input (``critic``: a vector) unless
        the critic is ``local``. Policies whose agents observe different spaces read each its own
        key of ``groups``, the others' zeros."""
        agents = list(env.possible_agents)
        names, index = self.groups(agents)
        spaces = [env.observation_space(a) for a in agents]
        if not self.agent_id and self.critic == "local" and len(names) == 1:
            return spaces[0]
        if any(s != spaces[0] for s in spaces):
            own = {names[index[j]]: spaces[j] for j in range(len(agents))}
            if any(isinstance(s, gym.spaces.Dict) and MASK_KEY in s.spaces for s in own.values()):
                raise UsageError(
                    f"the agents of '{self.module}' observe different spaces with an action_mask, and "
                    "advantage masks actions by one top-level action_mask; train an env whose agents "
                    "observe alike"
                )
            inner = {GROUPS_KEY: gym.spaces.Dict(own)}
        else:
            space = spaces[0]
            inner = dict(space.spaces) if isinstance(space, gym.spaces.Dict) else {"obs": space}
        added = (
            (AGENT_KEY, self.agent_id, "leave agent_id off"),
            (GROUP_KEY, len(names) > 1, "set policies=shared"),
            (CRITIC_KEY, self.critic != "local", "leave critic at local"),
        )
        padded = self.action_sizes(env)
        if padded is not None:
            if MASK_KEY in inner:
                raise UsageError(
                    f"the agents of '{self.module}' act in Discrete spaces of different sizes and observe an "
                    "action_mask; advantage masks the padded actions with its own: train an env whose "
                    "agents act alike, or whose observations have no action_mask"
                )
            inner[MASK_KEY] = gym.spaces.MultiBinary(max(padded))  # each agent's own actions
        for key, on, fix in added:
            if on and key in inner:
                raise UsageError(
                    f"the agents of '{self.module}' observe a '{key}' key already, which advantage adds "
                    f"itself; {fix}"
                )
        if self.agent_id:
            inner[AGENT_KEY] = gym.spaces.Discrete(len(agents))
        if len(names) > 1:
            inner[GROUP_KEY] = gym.spaces.Discrete(len(names))
        if self.critic != "local":
            try:
                if self.critic != "joint":
                    env.reset(seed=0)  # state() may need a reset first
                width = self.critic_input(env, None).shape[1]
            except (NotImplementedError, AttributeError):
                raise UsageError(
                    f"critic={self.critic} reads the env's global state(), and '{self.module}' has none; "
                    "use critic=joint (every agent's observation) or local"
                ) from None
            inner[CRITIC_KEY] = gym.spaces.Box(-np.inf, np.inf, (width,), np.float32)
        return gym.spaces.Dict(inner)

    def critic_input(self, env: Any, obs: dict[str, Any] | None) -> np.ndarray:
        """The centralized critic's input for each agent of ``env`` ``[A, width]``, from the agents'
        observations ``obs`` (an agent without one, finished, reads zeros; None: zeros throughout,
        for the width): the env's global state, every agent's observation, or the state and the
        agent's own, zero-padded to the widest agent's (MAPPO's EP, CL and AS inputs, Yu et al.
        2022 §4), then with ``agent_id`` the agent's index, one-hot."""
        agents = list(env.possible_agents)
        seen = obs or {}
        flat = []
        for a in agents:
            space = env.observation_space(a)
            if a in seen:
                flat.append(gym.spaces.flatten(space, seen[a]).astype(np.float32))
            else:
                flat.append(np.zeros(gym.spaces.flatdim(space), np.float32))
        parts = []
        if self.critic in ("state", "agent_state"):
            state = np.asarray(env.state(), dtype=np.float32).ravel()
            parts.append(np.broadcast_to(state if obs is not None else 0 * state, (len(agents), state.size)))
        if self.critic == "joint":
            joint = np.concatenate(flat)
            parts.append(np.broadcast_to(joint, (len(agents), joint.size)))
        if self.critic == "agent_state":
            own = np.zeros((len(agents), max(f.size for f in flat)), np.float32)
            for j, f in enumerate(flat):
                own[j, : f.size] = f
            parts.append(own)
        if self.agent_id:
            parts.append(np.eye(len(agents), dtype=np.float32))
        return np.concatenate(parts, 1)

    def vector(self, num_envs: int, seed: int, first_env: int = 0) -> ParallelVecEnv:
        return ParallelVecEnv(self, num_envs, seed, first_env)


class ParallelVecEnv:
    """N copies of a PettingZoo parallel env, stepped as N·A agent rows with same-step reset and
    exact, replayable state (the contract of :class:`~advantage.envs.vec.VecEnv`)."""

    def __init__(self, maker: PettingZoo, num_envs: int, seed: int, first_env: int = 0):
        if num_envs < 1:
            raise ValueError("num_envs must be at least 1")
        self.maker = maker
        self.copies = [direct(maker.parallel()) for _ in range(num_envs)]
        self.possible = list(self.copies[0].possible_agents)
        self.agents_per_env = len(self.possible)
        self.num_copies = num_envs
        self.num_envs = num_envs * self.agents_per_env  # rows: what the collector sees as envs
        self.seed, self.first_env = seed, first_env
        first = self.possible[0]
        self.single_action_space = maker.row_action_space(self.copies[0])
        sizes = maker.action_sizes(self.copies[0])
        # agents with fewer actions than the largest: each row's mask of its agent's own
        self.sizes = None if sizes is None else np.array(sizes)
        self._masks = None if sizes is None else (np.arange(max(sizes)) < self.sizes[:, None]).astype(np.int8)
        self.single_observation_space = maker.row_space(self.copies[0])
        self.layout = ObsLayout(self.single_observation_space)
        self.names, group_of = maker.groups(self.possible)
        self.group_of = np.array(group_of)  # each agent's policy
        self.grouped = len(self.names) > 1
        space = self.single_observation_space
        own = space.spaces.get(GROUPS_KEY) if isinstance(space, gym.spaces.Dict) else None
        self._blanks = None if own is None else {name: _zeros(own[name]) for name in self.names}
        # with several policies, each one's agents' mean return per episode (adversaries apart)
        self.metric_keys: tuple[str, ...] = tuple(f"return_{n}" for n in self.names) if self.grouped else ()
        self.episode_index = [0] * num_envs
        self.episode_length = np.zeros(num_envs, dtype=np.int64)
        self.episode_return = np.zeros(self.num_envs, dtype=np.float64)  # per row
        self.acting = np.zeros(self.num_envs, dtype=bool)  # which rows' agents act at the coming step
        self.log = ActionLog(num_envs)  # each copy's actions [A, ...] since its reset
        self._obs: tree.Tree | None = None
        self.exact = True
        self._stacked = _stacked_space(self.single_action_space, self.agents_per_env)
        self._dict_obs = isinstance(self.copies[0].observation_space(first), gym.spaces.Dict)

    def _rows(self, i: int) -> range:
        a = self.agents_per_env
        return range(i * a, (i + 1) * a)

    def _critic(self, i: int, obs: dict[str, Any]) -> np.ndarray | None:
        """Copy ``i``'s centralized critic input per agent, at its agents' observations ``obs``."""
        return None if self.maker.critic == "local" else self.maker.critic_input(self.copies[i], obs)

    def _write(self, target: tree.Tree, row: int, raw: Any, critic: np.ndarray | None) -> None:
        """Row ``row``'s observation: its agent's ``raw`` one, with its index and its row of the
        copy's ``critic`` input where the policy reads them."""
        j = row % self.agents_per_env
        if self._blanks is not None:  # each policy its own key, the others' zeros
            mine = self.names[self.group_of[j]]
            raw = {GROUPS_KEY: {name: raw if name == mine else blank for name, blank in self._blanks.items()}}
        elif self.maker.agent_id or critic is not None or self.grouped or self._masks is not None:
            raw = dict(raw) if self._dict_obs else {"obs": raw}
        if self._masks is not None:
            raw[MASK_KEY] = self._masks[j]
        if self.maker.agent_id:
            raw[AGENT_KEY] = j
        if self.grouped:
            raw[GROUP_KEY] = int(self.group_of[j])
        if critic is not None:
            raw[CRITIC_KEY] = critic[j]
        try:
            self.layout.write(target, row, raw)
        except (ValueError, TypeError, KeyError, IndexError, UsageError) as exc:
            agent, env = self.possible[row % self.agents_per_env], self.first_env + row // self.agents_per_env
            raise TrainingError(
                f"agent {agent} of env {env} returned an observation that does not fit its "
                f"observation_space ({self.layout}): {one_line(exc, 200)}"
            ) from None

    def _blank(self, target: tree.Tree, row: int) -> None:
        for leaf in tree.leaves(target):
            leaf[row] = 0

    def _reset_one(self, i: int, target: tree.Tree) -> None:
        env = self.copies[i]
        try:
            obs, _ = env.reset(seed=episode_seed(self.seed, self.first_env + i, self.episode_index[i]))
        except Exception as exc:
            raise _raise_env(exc, self.maker.module, f"reset() of env {self.first_env + i}") from exc
        self.log.restart(i)
        self.episode_length[i] = 0
        live = set(env.agents)
        critic = self._critic(i, obs)
        for j, row in enumerate(self._rows(i)):
            self.episode_return[row] = 0.0
            self.acting[row] = self.possible[j] in live
            if self.acting[row]:
                self._write(target, row, obs[self.possible[j]], critic)
            else:
                self._blank(target, row)

    def reset(self) -> tree.Tree:
        self._obs = self.layout.empty(self.num_envs)
        for i in range(self.num_copies):
            self._reset_one(i, self._obs)
        return tree.copy(self._obs)

    def _step_copy(self, i: int, actions: np.ndarray) -> tuple[dict, dict, dict, dict]:
        env = self.copies[i]
        live = set(env.agents)
        given = {agent: actions[j][()] for j, agent in enumerate(self.possible) if agent in live}
        if self.sizes is not None:
            wrong = [
                j for j, agent in enumerate(self.possible) if agent in given and actions[j] >= self.sizes[j]
            ]
            if wrong:
                j = wrong[0]
                raise TrainingError(
                    f"agent {self.possible[j]} of env {self.first_env + i} was given action "
                    f"{int(actions[j])} of its {int(self.sizes[j])}: its actions are padded to the largest "
                    "agent's and masked by the rows' action_mask, which the policy must read (leave "
                    "action_mask at auto)"
                )
        try:
            obs, rewards, terms, truncs, _ = env.step(given)
        except Exception as exc:
            raise _raise_env(
                exc, self.maker.module, f"step() of env {self.first_env + i}, episode {self.episode_index[i]}"
            ) from exc
        self.episode_length[i] += 1
        limit = self.maker.max_episode_steps
        if limit is not None and self.episode_length[i] >= limit:
            truncs = {agent: True for agent in given} | {a: v for a, v in truncs.items() if a not in given}
        return obs, rewards, terms, truncs

    def step(
        self, actions: np.ndarray
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        """Step every copy with its rows' actions (an idle row's is ignored); reset the copies whose
        agents have all finished. Returns what :meth:`VecEnv.step` returns, per row."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = self.agents_per_env
        per_copy = np.asarray(actions).reshape(self.num_copies, a, *np.shape(actions)[1:])
        self.log.append(per_copy)
        obs = self._obs
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        final_obs = None
        finished = EpisodeStats()
        for i in range(self.num_copies):
            acted = [row for row in self._rows(i) if self.acting[row]]
            raw_obs, raw_rewards, terms, truncs = self._step_copy(i, per_copy[i])
            ended_copy = not self.copies[i].agents or all(
                terms.get(self.possible[row % a], False) or truncs.get(self.possible[row % a], False)
                for row in acted
            )
            critic = self._critic(i, raw_obs)
            for row in self._rows(i):
                if not self.acting[row]:
                    terminated[row] = True  # idle: no transition, nothing to bootstrap from
                    continue
                agent = self.possible[row % a]
                r = float(raw_rewards.get(agent, 0.0))
                rewards[row] = r
                self.episode_return[row] += r
                term, trunc = bool(terms.get(agent, False)), bool(truncs.get(agent, False))
                if term or trunc or ended_copy:
                    terminated[row], truncated[row] = term, not term
                    if final_obs is None:
                        final_obs = tree.tree_map(np.zeros_like, obs)
                    if agent in raw_obs:
                        self._write(final_obs, row, raw_obs[agent], critic)
                    self.acting[row] = False
                    self._blank(obs, row)
                else:
                    self._write(obs, row, raw_obs[agent], critic)
            if ended_copy:
                rows = self._rows(i)
                returns = self.episode_return[rows.start : rows.stop]
                finished.returns.append(float(returns.mean()))
                for g, key in enumerate(self.metric_keys):
                    finished.metrics.setdefault(key, []).append(float(returns[self.group_of == g].mean()))
                finished.lengths.append(int(self.episode_length[i]))
                self.episode_index[i] += 1
                self._reset_one(i, obs)
        self.log.forget()
        return tree.copy(obs), rewards, terminated, truncated, final_obs, finished

    def checked_obs(self) -> tree.Tree:
        return self._obs

    def state(self) -> dict[str, Any]:
        """JSON: per copy, its episode index and every agent's actions since its reset."""
        return replay_state(self.seed, self.episode_index, self.log, self._obs)

    def restore(self, state: dict[str, Any]) -> tree.Tree:
        """Replay every copy's running episode from its seed and saved actions (see
        :meth:`VecEnv.restore`)."""
        histories = saved_histories(state, self.num_copies, self._stacked)
        self.seed = int(state["seed"])
        self._obs = self.layout.empty(self.num_envs)
        for i, saved in enumerate(state["envs"]):
            self.episode_index[i] = int(saved["episode"])
            self._reset_one(i, self._obs)
            for actions in histories[i]:
                acted = [row for row in self._rows(i) if self.acting[row]]
                raw_obs, raw_rewards, terms, truncs = self._step_copy(i, actions)
                if not self.copies[i].agents:
                    raise ended_early(i)
                critic = self._critic(i, raw_obs)
                for row in acted:
                    agent = self.possible[row % self.agents_per_env]
                    self.episode_return[row] += float(raw_rewards.get(agent, 0.0))
                    if terms.get(agent, False) or truncs.get(agent, False):
                        self.acting[row] = False
                        self._blank(self._obs, row)
                    else:
                        self._write(self._obs, row, raw_obs[agent], critic)
        blank = np.zeros((self.num_copies, *self._stacked.shape), dtype=self._stacked.dtype)
        self.log.rebuild(histories, blank)
        self.exact = checksum(self._obs) == state.get("obs_checksum")
        return tree.copy(self._obs)

    def close(self) -> None:
        for env in self.copies:
            env.close()


def _stacked_space(space: gym.Space, agents: int) -> gym.Space:
    """The space of one copy's actions, one per agent: ``[A, *shape]``."""
    if isinstance(space, gym.spaces.Discrete):
        return gym.spaces.MultiDiscrete(np.full(agents, space.n), start=np.full(agents, space.start))
    if isinstance(space, gym.spaces.MultiDiscrete):
        return gym.spaces.MultiDiscrete(
            np.stack([space.nvec] * agents), start=np.stack([space.start] * agents)
        )
    if isinstance(space, gym.spaces.Box):
        return gym.spaces.Box(
            np.stack([space.low] * agents), np.stack([space.high] * agents), dtype=space.dtype
        )
    if isinstance(space, gym.spaces.MultiBinary):
        return gym.spaces.MultiBinary([agents, *np.atleast_1d(space.n)])
    raise UsageError(
        f"advantage steps PettingZoo agents with Discrete, MultiDiscrete, MultiBinary or Box actions, "
        f"not {space}"
    )
