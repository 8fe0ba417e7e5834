"""PettingZoo environments as vector envs whose rows are agents.

A PettingZoo module (``mpe2.simple_spread_v3``, ``pettingzoo.sisl.pursuit_v5``) is named by its
import path; its ``parallel_env`` is made. N copies of a game of A agents are stepped as N·A rows,
row ``i·A + j`` being agent j (in ``possible_agents`` order) of copy i, so every on-policy
collector, loss and checkpoint of the library sees what it sees for N·A single-agent envs: one
policy shared by all agents (IPPO with parameter sharing, de Witt et al. 2020), optionally told
which agent it plays (``agent_id``: the agent's index as a one-hot input).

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
team's return per agent, the figure the MAPPO paper reports), its length the copy's steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.core import tree
from advantage.core.episodes import EpisodeStats
from advantage.core.parts import hp
from advantage.core.spaces import CRITIC_KEY, ObsLayout
from advantage.envs.selfplay import FIXED, TurnGame, import_pettingzoo, make_pettingzoo
from advantage.envs.vec import ActionLog, checksum, ended_early, episode_seed, replay_state, saved_histories
from advantage.errors import TrainingError, UsageError, one_line

AGENT_KEY = "agent"  # the observation key of the agent's index (agent_id)
CRITICS = ("local", "state", "joint", "agent_state")
POOL_RULES = ("latest", "uniform", "prioritized")  # self-play's draws from the learner's snapshots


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

    opponents: str = hp(
        "latest",
        "turn-based games (self-play): the opponent of each episode, drawn from the pool of the "
        "learner's snapshots: latest | uniform | prioritized (by the learner's losses to it) | or a "
        "fixed player: random | minimax (connect four)",
    )
    pool_size: int = hp(10, "self-play: the learner's snapshots kept as opponents")
    snapshot_every: int = hp(10, "self-play: iterations between the learner's snapshots")
    eval_opponent: str = hp("random", "turn-based games: whom evaluation plays, random | minimax")

    def __post_init__(self) -> None:
        if self.critic not in CRITICS:
            raise UsageError(f"critic must be one of {', '.join(CRITICS)}, got '{self.critic}'")
        if self.opponents not in (*POOL_RULES, *FIXED):
            raise UsageError(
                f"opponents must be one of {', '.join((*POOL_RULES, *FIXED))}, got '{self.opponents}'"
            )
        if self.eval_opponent not in FIXED:
            raise UsageError(f"eval_opponent must be one of {', '.join(FIXED)}, got '{self.eval_opponent}'")
        if self.pool_size < 1 or self.snapshot_every < 1:
            raise UsageError("pool_size and snapshot_every must be at least 1")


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
    game = TurnGame(module, dict(kwargs), part.eval_opponent)
    game.check()
    return game


@dataclass(frozen=True)
class PettingZoo:
    """How to make the envs of a PettingZoo module: ``parallel_env(**kwargs)``, N copies stepped
    as agent rows by :meth:`vector`. Plain data, like :class:`~advantage.envs.make.GymMaker`."""

    module: str
    kwargs: dict[str, Any]
    max_episode_steps: int | None
    agent_id: bool
    critic: str = "local"

    @classmethod
    def of(
        cls, module: str, kwargs: dict[str, Any], max_episode_steps: int | None, part: AgentsPart
    ) -> PettingZoo:
        """The maker of ``module``, checked: it imports, has ``parallel_env``, makes an env with
        ``kwargs``, and its agents share one observation and one action space. Raises UsageError."""
        maker = cls(module, dict(kwargs), max_episode_steps, part.agent_id, part.critic)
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

    def _check(self, env: Any) -> None:
        agents = list(env.possible_agents)
        if not agents:
            raise UsageError(f"PettingZoo env '{self.module}' has no agents")
        for kind in ("observation", "action"):
            spaces = {a: getattr(env, f"{kind}_space")(a) for a in agents}
            first = spaces[agents[0]]
            other = next((a for a in agents if spaces[a] != first), None)
            if other is not None:
                raise UsageError(
                    f"the agents of '{self.module}' have different {kind} spaces ({agents[0]}: "
                    f"{one_line(first, 60)}, {other}: {one_line(spaces[other], 60)}), and one policy "
                    "shared by all agents needs one; train a PettingZoo env whose agents are alike"
                )

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        """(observation space, action space) of one row: one agent, as the policy sees it."""
        env = self.parallel()
        try:
            return self.row_space(env), env.action_space(env.possible_agents[0])
        finally:
            env.close()

    def row_space(self, env: Any) -> gym.Space:
        """An agent's observation space, with its index when ``agent_id`` is on and the critic's
        own input (``critic``: a vector) unless the critic is ``local``."""
        agents = list(env.possible_agents)
        space = env.observation_space(agents[0])
        if not self.agent_id and self.critic == "local":
            return space
        inner = dict(space.spaces) if isinstance(space, gym.spaces.Dict) else {"obs": space}
        for key, on in ((AGENT_KEY, self.agent_id), (CRITIC_KEY, self.critic != "local")):
            if on and key in inner:
                raise UsageError(
                    f"the agents of '{self.module}' observe a '{key}' key already, which advantage adds "
                    f"itself; leave {'agent_id off' if key == AGENT_KEY else 'critic at local'}"
                )
        if self.agent_id:
            inner[AGENT_KEY] = gym.spaces.Discrete(len(agents))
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
        agent's own (MAPPO's EP, CL and AS inputs, Yu et al. 2022 §4), then with ``agent_id`` the
        agent's index, one-hot."""
        agents = list(env.possible_agents)
        space = env.observation_space(agents[0])
        seen = obs or {}
        own = np.stack([
            gym.spaces.flatten(space, seen[a]).astype(np.float32) if a in seen
            else np.zeros(gym.spaces.flatdim(space), np.float32)
            for a in agents
        ])  # fmt: skip
        parts = []
        if self.critic in ("state", "agent_state"):
            state = np.asarray(env.state(), dtype=np.float32).ravel()
            parts.append(np.broadcast_to(state if obs is not None else 0 * state, (len(agents), state.size)))
        if self.critic == "joint":
            parts.append(np.broadcast_to(own.ravel(), (len(agents), own.size)))
        if self.critic == "agent_state":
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
        self.copies = [maker.parallel() for _ in range(num_envs)]
        self.possible = list(self.copies[0].possible_agents)
        self.agents_per_env = len(self.possible)
        self.num_copies = num_envs
        self.num_envs = num_envs * self.agents_per_env  # rows: what the collector sees as envs
        self.seed, self.first_env = seed, first_env
        first = self.possible[0]
        self.single_action_space = self.copies[0].action_space(first)
        self.single_observation_space = maker.row_space(self.copies[0])
        self.layout = ObsLayout(self.single_observation_space)
        self.metric_keys: tuple[str, ...] = ()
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
        if self.maker.agent_id or critic is not None:
            raw = dict(raw) if self._dict_obs else {"obs": raw}
            if self.maker.agent_id:
                raw[AGENT_KEY] = j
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
                finished.returns.append(float(self.episode_return[rows.start : rows.stop].mean()))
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
