"""N copies of one environment stepped in lockstep: the one place episode ends are handled.

Gymnasium 1.x vector envs reset a finished env on the *next* call to ``step``, which
then returns a reset observation with reward 0 that is no transition at all. This
vector env resets in the same call instead and hands the real final observation back
explicitly, so every row it returns is a true transition (s, a, r, s') and the caller
can bootstrap a truncated episode from V(final observation):

    obs, rewards, terminated, truncated, final_obs = envs.step(actions)
    # obs[i] starts a new episode wherever terminated[i] | truncated[i];
    # final_obs[i] is then the observation the ended episode really finished in.

Every episode is reset with its own seed, derived from (seed, env index, episode
index). So the state of a running episode is just (its seed, the actions taken since
its reset), which :meth:`VecEnv.state` saves as JSON and :meth:`VecEnv.restore` replays:
a resumed run sees exactly the environment states it would have seen uninterrupted.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.core import tree
from advantage.core.episodes import EpisodeStats
from advantage.core.ram import require_memory, resident_memory
from advantage.core.spaces import ObsLayout
from advantage.errors import CheckpointError, TrainingError, UsageError, one_line

MIN_ENV_BYTES = 64 << 10  # the least one env is taken to cost when its own cost cannot be seen


def episode_seed(seed: int, env_index: int, episode: int) -> int:
    """A well-mixed 31-bit seed for episode ``episode`` of env ``env_index``."""
    return int(np.random.SeedSequence([seed, env_index, episode]).generate_state(1)[0] >> 1)


class ActionLog:
    """The actions each env took since its replay point (the seeded reset its state is replayed
    from), in one shared list: ``actions[k]`` is the action vector of step ``first + k``."""

    def __init__(self, num_envs: int):
        self.actions: list[np.ndarray] = []
        self.first = 0  # the step of actions[0]
        self.step = 0  # steps taken
        self.start = [0] * num_envs  # the step each env's replay point came after

    def append(self, actions: np.ndarray) -> None:
        self.actions.append(np.array(actions, copy=True))
        self.step += 1

    def restart(self, i: int) -> None:
        """Env ``i`` has a new replay point now: its earlier actions are no longer needed."""
        self.start[i] = self.step

    def forget(self) -> None:
        """Drop the actions no env needs any more."""
        oldest = min(self.start)
        if oldest > self.first:
            del self.actions[: oldest - self.first]
            self.first = oldest

    def history(self, i: int) -> list:
        """Env ``i``'s actions since its replay point, as JSON lists."""
        return [a[i].tolist() for a in self.actions[self.start[i] - self.first :]]

    def rebuild(self, histories: list[np.ndarray], blank: np.ndarray) -> None:
        """The log of envs that have just replayed ``histories`` (one array each), aligned so that
        every history ends now; ``blank`` is one step's action vector, filled where an env's
        history had not begun."""
        longest = max((len(h) for h in histories), default=0)
        self.first, self.step = 0, longest
        self.start = [longest - len(h) for h in histories]
        self.actions = [blank.copy() for _ in range(longest)]
        for i, history in enumerate(histories):
            for k, a in enumerate(history):
                self.actions[self.start[i] + k][i] = a


def replay_state(seed: int, episode_index: list[int], log: ActionLog, obs: tree.Tree) -> dict[str, Any]:
    """The JSON state of envs replayed from their seeds: each env's episode index and its actions
    since that episode's reset, and a checksum of the observations they are at."""
    running = [{"episode": e, "actions": log.history(i)} for i, e in enumerate(episode_index)]
    return {"seed": seed, "envs": running, "obs_checksum": checksum(obs)}


def saved_histories(state: dict[str, Any], num_envs: int, space: gym.Space) -> list[np.ndarray]:
    """The saved actions of each of ``num_envs`` envs (:func:`saved_actions`); CheckpointError
    where the checkpoint has another number of envs."""
    if len(state["envs"]) != num_envs:
        raise CheckpointError(
            f"checkpoint has {len(state['envs'])} envs but this run has {num_envs}; "
            "resume with the run's own num_envs"
        )
    return [saved_actions(space, i, saved["actions"]) for i, saved in enumerate(state["envs"])]


def ended_early(i: int) -> CheckpointError:
    return CheckpointError(
        f"replaying env {i} ended its episode early: the environment is not deterministic under its "
        "seed (or the checkpoint was edited), so this run cannot be resumed exactly"
    )


def saved_actions(space: gym.Space, i: int, actions: list) -> np.ndarray:
    """A checkpoint's actions for env ``i`` as an array ``[steps, *action_shape]``; CheckpointError
    unless every one is an action of ``space``."""
    try:
        raw = np.asarray(actions)
        with np.errstate(invalid="ignore"):  # NaN or inf cast to an int: refused just below
            history = raw.astype(space.dtype).reshape(len(actions), *space.shape)
        valid = _actions_of(space, raw, history)
    except (TypeError, ValueError, OverflowError):
        valid = False
    if not valid:
        raise CheckpointError(
            f"checkpoint's saved actions of env {i} are not actions of {one_line(space, 80)}; "
            "the file was edited or belongs to another env"
        )
    return history


def checksum(obs: tree.Tree) -> str:
    """A short digest of observations, to tell whether a replay reproduced them."""
    digest = hashlib.sha256()
    for leaf in tree.leaves(obs):
        digest.update(np.ascontiguousarray(leaf).tobytes())
    return digest.hexdigest()[:16]


class VecEnv:
    """Synchronous vector env with same-step autoreset and exact, replayable state."""

    def __init__(self, make_env: Callable[[], gym.Env], num_envs: int, seed: int, first_env: int = 0):
        """``first_env``: the global index of env 0, which its episodes' seeds derive from (a DD-PPO
        rank steps envs ``first_env`` … of the run's whole set)."""
        if num_envs < 1:
            raise ValueError("num_envs must be at least 1")
        self.envs = [make_env()]
        if num_envs > 2:  # the second env's cost (the first one's includes one-time imports)
            before = resident_memory()
            self.envs.append(make_env())
            after = resident_memory()
            each = max(MIN_ENV_BYTES, after - before) if before is not None and after is not None else 0
            require_memory(each * (num_envs - 2), f"{num_envs:,} environments", "lower num_envs")
        self.envs += [make_env() for _ in range(num_envs - len(self.envs))]
        self.num_envs = num_envs
        self.seed = seed
        self.first_env = first_env
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.metric_keys = tuple(_attribute(self.envs[0], "episode_metrics", ()))
        try:
            self.layout = ObsLayout(self.single_observation_space)
        except UsageError:
            self.close()
            raise
        self.episode_index = [0] * num_envs
        self.episode_return = np.zeros(num_envs, dtype=np.float64)
        self.episode_length = np.zeros(num_envs, dtype=np.int64)
        self.log = ActionLog(num_envs)  # each running episode's actions since its reset
        self._obs: tree.Tree | None = None  # [N, ...] per leaf
        self.exact = True  # False after a restore whose replay did not reproduce the obs

    def reset(self) -> tree.Tree:
        """Start a fresh episode in every env; returns the observations, leaves ``[N, ...]``."""
        self._obs = self.layout.empty(self.num_envs)
        for i in range(self.num_envs):
            self._write(self._obs, i, self._reset_one(i))
        return tree.copy(self._obs)

    def _write(self, target: tree.Tree, i: int, raw: Any) -> None:
        try:
            self.layout.write(target, i, raw)
        except (ValueError, TypeError, KeyError, IndexError, UsageError) as exc:
            raise TrainingError(
                f"env {self.first_env + i} returned an observation that does not fit its observation_space "
                f"({self.layout}): {one_line(exc, 200)}; make the env's observations match its space"
            ) from None

    def _reset_one(self, i: int) -> np.ndarray:
        try:
            obs, _ = self.envs[i].reset(
                seed=episode_seed(self.seed, self.first_env + i, self.episode_index[i])
            )
        except Exception as exc:
            raise _env_failed(exc, self.first_env + i, "reset()", self.episode_index[i], 0) from exc
        self.log.restart(i)
        self.episode_return[i] = 0.0
        self.episode_length[i] = 0
        return obs

    def step(
        self, actions: np.ndarray
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        """Step every env; reset the ones that ended.

        Returns ``(obs, rewards, terminated, truncated, final_obs, finished)``: ``final_obs``
        is None when no episode ended, else a tree whose rows are valid where
        ``terminated | truncated``; ``finished`` holds those episodes' returns and lengths.
        """
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        obs = self._obs
        rewards = np.empty(n, dtype=np.float64)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        self.log.append(actions)
        final_obs = None
        finished = EpisodeStats()
        for i, env in enumerate(self.envs):
            try:
                o, r, term, trunc, info = env.step(actions[i])
            except Exception as exc:
                raise _env_failed(
                    exc, self.first_env + i, "step()", self.episode_index[i], self.episode_length[i]
                ) from exc
            rewards[i] = r
            self.episode_return[i] += r
            self.episode_length[i] += 1
            if term or trunc:
                terminated[i], truncated[i] = term, trunc and not term
                if final_obs is None:
                    final_obs = tree.tree_map(np.zeros_like, obs)
                self._write(final_obs, i, o)
                finished.returns.append(float(self.episode_return[i]))
                finished.lengths.append(int(self.episode_length[i]))
                for key in self.metric_keys:
                    finished.metrics.setdefault(key, []).append(float(info[key]))
                self.episode_index[i] += 1
                o = self._reset_one(i)
            self._write(obs, i, o)
        self.log.forget()
        return tree.copy(obs), rewards, terminated, truncated, final_obs, finished

    def checked_obs(self) -> tree.Tree:
        """The observations the checksum of :meth:`state` covers (the last step's)."""
        return self._obs

    def state(self) -> dict[str, Any]:
        """JSON-serializable state: per env, its episode index and the actions since reset."""
        return replay_state(self.seed, self.episode_index, self.log, self._obs)

    def restore(self, state: dict[str, Any]) -> tree.Tree:
        """Rebuild the saved episodes by reset-with-seed and replay; returns the observations.

        Raises CheckpointError if the replay ends an episode early (the env is not
        deterministic under its seed); sets ``self.exact`` to False if the replayed
        observations differ from the saved ones (resumed, but not bit-for-bit).
        """
        space = self.single_action_space
        histories = saved_histories(state, self.num_envs, space)
        self.seed = int(state["seed"])
        self._obs = self.layout.empty(self.num_envs)
        for i, saved in enumerate(state["envs"]):
            self.episode_index[i] = int(saved["episode"])
            o = self._reset_one(i)
            for a in histories[i]:
                o, r, term, trunc, _ = self.envs[i].step(a[()])  # 0-d: a scalar
                self.episode_return[i] += r
                self.episode_length[i] += 1
                if term or trunc:
                    raise ended_early(i)
            self._write(self._obs, i, o)
        self.log.rebuild(histories, np.zeros((self.num_envs, *space.shape), dtype=space.dtype))
        self.exact = checksum(self._obs) == state.get("obs_checksum")
        return tree.copy(self._obs)

    def close(self) -> None:
        for env in self.envs:
            env.close()


def vector_env(make: Any, num_envs: int, seed: int, first_env: int = 0) -> Any:
    """``num_envs`` envs of ``make`` (an ``env_factory`` result): a :class:`VecEnv`, or the
    native vector env of a maker that builds its own (an Atari game); ``first_env`` is env 0's
    global index (:class:`VecEnv`)."""
    build = getattr(make, "vector", None)
    if build is not None:
        return build(num_envs, seed, first_env)
    return VecEnv(make, num_envs, seed, first_env)


def env_spaces(make: Any) -> tuple[gym.Space, gym.Space]:
    """(observation space, action space) of one env of ``make``."""
    if hasattr(make, "spaces"):
        return make.spaces()
    env = make()
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def _actions_of(space: gym.Space, raw: np.ndarray, history: np.ndarray) -> bool:
    """Whether every row of ``history`` (``raw`` as parsed, before the cast) is an action of ``space``.

    Box actions need only be finite: the agents clip them to the bounds in float arithmetic whose
    last bit may round past a bound, which a Box env takes anyway. Integer spaces need integers.
    """
    if len(history) == 0:
        return True
    if isinstance(space, gym.spaces.Box):
        return bool(np.isfinite(history).all())
    if raw.dtype.kind not in "iub":
        return False
    if isinstance(space, gym.spaces.Discrete | gym.spaces.MultiDiscrete):
        high = space.start + (space.n if isinstance(space, gym.spaces.Discrete) else space.nvec)
        return bool(((raw >= space.start) & (raw < high)).all())
    return all(space.contains(a[()]) for a in history)


def _env_failed(exc: Exception, i: int, call: str, episode: int, t: int) -> TrainingError:
    """``i``: the env's index in the run's whole set (what its episodes' seeds derive from)."""
    return TrainingError(
        f"the environment raised {type(exc).__name__} in {call} (env {i}, episode {episode}, "
        f"step {t}): {one_line(exc, 200)}"
    )


def _attribute(env: gym.Env, name: str, default: Any) -> Any:
    """``name`` of ``env``'s outermost wrapper that has it, or of the env itself; else ``default``."""
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return default
