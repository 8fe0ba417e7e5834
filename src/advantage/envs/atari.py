"""Atari 2600 games from pixels: the standard preprocessing on ale-py's native vector env.

Mnih et al. 2015 (Nature DQN) and Machado et al. 2018 ("Revisiting the Arcade Learning
Environment") fixed how agents see and play Atari. Every option is a field of the config's
``atari`` part (:class:`AtariPart`) with the usual default:

=========================  =========  ====================================================
field                      default    what it does
=========================  =========  ====================================================
noop_max                   30         a random number (0 … noop_max − 1) of no-ops after each reset
frame_skip                 4          emulator frames per action; with max_pool the last two
max_pool                   true       are max-pooled (sprites that flicker between frames)
screen_size, grayscale     84, true   each frame is resized (area interpolation) to a square
frame_stack                4          the observation is the last frame_stack frames (zeros
                                      before the game's first)
episodic_life              true       a lost life ends the *training* episode; the game goes on
fire_reset                 true       FIRE after each reset, in games that have it
clip_rewards               true       train on sign(reward); scores are logged raw
repeat_action_probability  the id's   sticky actions (0.25 for v5 ids, 0 for v4 ones)
full_action_space          false      the game's minimal action set
max_frames                 108 000    truncation, in emulator frames (30 minutes of play)
env_threads                0          threads stepping the games (0: one per core)
=========================  =========  ====================================================

Emulation, frame skip, max-pool, resizing, stacking, no-ops, FIRE and sticky actions are
ale-py's C++ ``AtariVectorEnv``. Episodic life and reward clipping are done here, from the
env's raw rewards and lives: so the logged score is the whole game's, and a lost life never
resets the game (ale-py's own ``episodic_life`` restarts the game at every lost life).
Evaluation plays whole games on raw rewards (:meth:`AtariGame.for_evaluation`).

Exact resume, as :class:`advantage.envs.vec.VecEnv`: an env's state is its seed and the
actions since its seeded reset, which a restore replays. Seeding an ALE reloads its ROM
(0.1 s), so an env is re-seeded not at every game but at the first game end
``RESEED_STEPS`` steps after its last seeding; the games in between reset inside the
emulator, whose random state carries on. A restore therefore replays at most
``RESEED_STEPS`` steps plus one game per env.

An id made with ``env_kwargs`` (``obs_type=ram``, ``mode``, ``difficulty``: options the native
env lacks) is made by ``gymnasium.make`` like any other env, without this preprocessing; an
env_kwarg named after a field (``repeat_action_probability``, ``full_action_space``) is refused,
so that a sticky-action setting cannot drop the preprocessing unseen. ``advantage eval
--env-kwargs`` takes the fields themselves (``repeat_action_probability=0``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.core.episodes import EpisodeStats
from advantage.core.parts import hp
from advantage.core.ram import require_memory
from advantage.core.spaces import ObsLayout
from advantage.envs.vec import ActionLog, checksum, episode_seed, saved_actions
from advantage.errors import CheckpointError, UsageError

RESEED_STEPS = 10_000
ALE_ENV_BYTES = 4 << 20  # one emulator with its frame buffers, measured (about 3 MiB), rounded up
RAW_SCREEN = (210, 160)  # the Atari's own frame, height × width


@dataclass
class AtariPart:
    """Atari's preprocessing (ALE game ids only), Mnih et al. 2015 / Machado et al. 2018."""

    noop_max: int = hp(30, "up to noop_max - 1 random no-ops after each reset (0: none)")
    frame_skip: int = hp(4, "emulator frames per action")
    max_pool: bool = hp(True, "max-pool the last two frames of each action (flickering sprites)")
    screen_size: int = hp(84, "frames resized to screen_size x screen_size")
    grayscale: bool = hp(True, "grey frames (false: RGB)")
    frame_stack: int = hp(4, "the observation is the last frame_stack frames")
    episodic_life: bool = hp(True, "a lost life ends the training episode, not the game")
    fire_reset: bool = hp(True, "press FIRE after each reset in games that have it")
    clip_rewards: bool = hp(True, "train on sign(reward); scores are logged raw")
    repeat_action_probability: float | None = hp(
        None, "sticky actions; None: the id's own (0.25 for v5 ids, 0 for v4 ones)"
    )
    full_action_space: bool = hp(False, "all 18 joystick actions (false: the game's minimal set)")
    max_frames: int = hp(108_000, "truncate a game at this many emulator frames (30 min)")
    env_threads: int = hp(0, "threads stepping the emulators (0: one per core, at most num_envs)")

    def __post_init__(self) -> None:
        for name in ("noop_max", "env_threads"):
            if getattr(self, name) < 0:
                raise UsageError(f"{name} must be 0 or more, got {getattr(self, name)}")
        for name in ("frame_skip", "frame_stack", "max_frames"):
            if getattr(self, name) < 1:
                hint = " (1: the last frame alone)" if name == "frame_stack" else ""
                raise UsageError(f"{name} must be at least 1{hint}, got {getattr(self, name)}")
        if not 1 <= self.screen_size <= 1024:
            raise UsageError(f"screen_size must lie in [1, 1024] pixels, got {self.screen_size}")
        if self.repeat_action_probability is not None and not 0 <= self.repeat_action_probability <= 1:
            raise UsageError(
                f"repeat_action_probability must lie in [0, 1], got {self.repeat_action_probability}"
            )

    def changed(self) -> list[str]:
        """The fields set away from their defaults."""
        default = AtariPart()
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) != getattr(default, f.name)]


def preprocessing_defaults() -> dict[str, Any]:
    """The preprocessing fields with their defaults (a saved config of the format before parts had
    them all, whatever its algorithm)."""
    return {f.name: getattr(AtariPart(), f.name) for f in dataclasses.fields(AtariPart)}


INSTALL = "pip install 'advantage[atari]'"


def ale_spec(name: str) -> gym.envs.registration.EnvSpec | None:
    """The registered spec of an ALE game id (``ALE/Pong-v5``, ``PongNoFrameskip-v4``), else None.

    ale-py registers its ids when imported; it is imported here only for a name that is not
    registered yet, and a missing ale-py is a UsageError for an ``ALE/`` name."""
    if ":" in name:
        return None
    if name not in gym.registry:
        if importlib.util.find_spec("ale_py") is None:
            if name.startswith("ALE/"):
                raise UsageError(f"'{name}' is an Atari game and needs the Atari extra: {INSTALL}")
            return None
        import ale_py  # the [atari] extra

        gym.register_envs(ale_py)
    spec = gym.registry.get(name)
    if spec is None or spec.entry_point != "ale_py.env:AtariEnv":
        return None
    return spec


@dataclass(frozen=True)
class AtariGame:
    """What makes the vector env of one game: its ROM and its preprocessing. ``env_factory``
    returns one for an ALE id; :func:`advantage.envs.vec.vector_env` calls :meth:`vector`."""

    env_id: str
    rom: str  # ale-py's ROM name, e.g. "pong"
    noop_max: int
    frame_skip: int
    max_pool: bool
    height: int
    width: int
    grayscale: bool
    frame_stack: int
    episodic_life: bool
    fire_reset: bool
    clip_rewards: bool
    repeat_action_probability: float
    full_action_space: bool
    max_frames: int
    env_threads: int

    def vector(self, num_envs: int, seed: int, first_env: int = 0) -> AtariVecEnv:
        return AtariVecEnv(self, num_envs, seed, first_env)

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        """(observation space, action space) of one env."""
        envs = self.vector(1, 0)
        envs.close()
        return envs.single_observation_space, envs.single_action_space

    def for_evaluation(self) -> AtariGame:
        """Whole games on raw rewards: what a score means."""
        return dataclasses.replace(self, episodic_life=False, clip_rewards=False)

    def screen(self) -> AtariGame:
        """The same game as a person sees it: full-size RGB frames, one at a time, no pooling."""
        height, width = RAW_SCREEN
        return dataclasses.replace(
            self, height=height, width=width, grayscale=False, frame_stack=1, max_pool=False
        )


def atari_game(
    name: str, env_kwargs: dict, max_episode_steps: int | None, options: AtariPart | None
) -> AtariGame | None:
    """The :class:`AtariGame` of an ALE id with the config's preprocessing ``options``, or None
    for any other env. UsageError where the options do not apply: preprocessing asked of an env
    that does not have it."""
    options = options or AtariPart()
    spec = ale_spec(name)
    fields = [f.name for f in dataclasses.fields(AtariPart)]
    if spec is not None and (named := sorted(set(fields) & env_kwargs.keys())):
        raise UsageError(
            f"{', '.join(named)} in env_kwargs would make '{name}' by gymnasium.make without the "
            f"Atari preprocessing; set the preprocessing field instead: --set {named[0]}=VALUE"
        )
    if spec is None or env_kwargs:
        changed = sorted(options.changed())
        if changed:
            what = f"'{name}' with env_kwargs" if spec is not None else f"'{name}'"
            raise UsageError(
                f"{', '.join(changed)} configure the Atari preprocessing, which {what} does not "
                "have (it is for ALE game ids without env_kwargs); remove them"
            )
        return None
    sticky = options.repeat_action_probability
    if sticky is None:
        sticky = float(spec.kwargs.get("repeat_action_probability", 0.25))
    max_frames = options.max_frames
    if max_episode_steps is not None:
        max_frames = min(max_frames, max_episode_steps * options.frame_skip)
    o, size = options, options.screen_size
    return AtariGame(
        name, spec.kwargs["game"], o.noop_max, o.frame_skip, o.max_pool, size, size, o.grayscale,
        o.frame_stack, o.episodic_life, o.fire_reset, o.clip_rewards, sticky, o.full_action_space,
        max_frames, o.env_threads,
    )  # fmt: skip


class AtariVecEnv:
    """N games stepped by ale-py's threads, with :class:`advantage.envs.vec.VecEnv`'s contract:
    same-step resets, the real final observation of each ended episode, and exact state."""

    def __init__(self, game: AtariGame, num_envs: int, seed: int, first_env: int = 0):
        if num_envs < 1:
            raise ValueError("num_envs must be at least 1")
        require_memory(num_envs * ALE_ENV_BYTES, f"{num_envs:,} Atari emulators", "lower num_envs")
        from ale_py.vector_env import AtariVectorEnv  # the [atari] extra

        self.game = game
        self.native = AtariVectorEnv(
            game.rom,
            num_envs,
            num_threads=game.env_threads,
            autoreset_mode="SameStep",
            img_height=game.height,
            img_width=game.width,
            grayscale=game.grayscale,
            stack_num=game.frame_stack,
            frameskip=game.frame_skip,
            maxpool=game.max_pool,
            noop_max=game.noop_max,
            episodic_life=False,
            life_loss_info=False,
            reward_clipping=False,
            use_fire_reset=game.fire_reset,
            max_num_frames_per_episode=game.max_frames,
            repeat_action_probability=game.repeat_action_probability,
            full_action_space=game.full_action_space,
        )
        self.num_envs = num_envs
        self.seed = seed
        self.first_env = first_env
        k, h, w = game.frame_stack, game.height, game.width
        shape = (k, h, w) if game.grayscale else (3 * k, h, w)  # RGB: each frame's 3 channels in turn
        self.single_observation_space = gym.spaces.Box(0, 255, shape, np.uint8)
        self.single_action_space = self.native.single_action_space
        self.layout = ObsLayout(self.single_observation_space)
        self.segment = [0] * num_envs  # seeded resets of each env before its current one
        self.ended = [0] * num_envs  # games each env finished since its seeded reset
        self.episode_index = [0] * num_envs
        self.episode_return = np.zeros(num_envs, dtype=np.float64)  # the raw score of the running game
        self.episode_length = np.zeros(num_envs, dtype=np.int64)
        self.lives = np.zeros(num_envs, dtype=np.int64)
        self.log = ActionLog(num_envs)
        self._obs: np.ndarray | None = None
        self.exact = True

    def _view(self, frames: np.ndarray) -> np.ndarray:
        """ale-py's ``[N, K, H, W(, 3)]`` frames as this env's observations."""
        if self.game.grayscale:
            return frames
        n, k, h, w, c = frames.shape
        return np.ascontiguousarray(frames.transpose(0, 1, 4, 2, 3)).reshape(n, k * c, h, w)

    def _seeds(self, envs: list[int]) -> np.ndarray:
        return np.array(
            [episode_seed(self.seed, self.first_env + i, self.segment[i]) for i in envs], dtype=np.int64
        )

    def _reset(self, envs: list[int], full: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Seeded resets of ``envs``; returns every env's frames and lives."""
        mask = None if full else {"reset_mask": np.isin(np.arange(self.num_envs), envs)}
        frames, info = self.native.reset(seed=self._seeds(envs), options=mask)
        return frames, info["lives"].astype(np.int64)

    def reset(self) -> np.ndarray:
        everyone = list(range(self.num_envs))
        frames, self.lives = self._reset(everyone, full=True)
        for i in everyone:
            self.log.restart(i)
            self.ended[i] = 0
        self.episode_return[:] = 0.0
        self.episode_length[:] = 0
        self._obs = self._view(frames)
        return self._obs

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, EpisodeStats]:
        """Step every game; see :meth:`advantage.envs.vec.VecEnv.step`. ``rewards`` are the
        training rewards (clipped if ``clip_rewards``); ``finished`` holds raw game scores."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=np.int64)
        self.log.append(actions)
        frames, raw, game_over, time_out, info = self.native.step(actions)
        raw = raw.astype(np.float64)
        lives = info["lives"].astype(np.int64)
        ended = game_over | time_out
        lost_life = (lives < self.lives) & ~ended
        terminated = game_over | lost_life if self.game.episodic_life else game_over.copy()
        truncated = time_out & ~terminated
        rewards = np.sign(raw) if self.game.clip_rewards else raw
        self.episode_return += raw
        self.episode_length += 1
        obs = self._view(frames)
        final_obs = None
        finished = EpisodeStats()
        if terminated.any() or truncated.any():
            final_obs = obs.copy()  # a lost life: the game goes on from this very observation
            if ended.any():
                final_obs[ended] = self._view(info["final_obs"])[ended]
        if ended.any():
            reseed = []
            for i in np.flatnonzero(ended):
                finished.returns.append(float(self.episode_return[i]))
                finished.lengths.append(int(self.episode_length[i]))
                self.episode_index[i] += 1
                self.episode_return[i] = 0.0
                self.episode_length[i] = 0
                self.ended[i] += 1
                if self.log.step - self.log.start[i] >= RESEED_STEPS:
                    reseed.append(int(i))
            if reseed:
                for i in reseed:
                    self.segment[i] += 1
                    self.ended[i] = 0
                    self.log.restart(i)
                frames, reset_lives = self._reset(reseed)
                obs[reseed] = self._view(frames)[reseed]
                lives[reseed] = reset_lives[reseed]
        self.lives = lives
        self.log.forget()
        self._obs = obs
        return obs, rewards, terminated, truncated, final_obs, finished

    def state(self) -> dict[str, Any]:
        """JSON-serializable state: per env, its seeding, its games and the actions since seeding."""
        envs = [
            {
                "segment": self.segment[i],
                "episode": self.episode_index[i],
                "ended": self.ended[i],
                "actions": self.log.history(i),
            }
            for i in range(self.num_envs)
        ]
        return {"seed": self.seed, "envs": envs, "obs_checksum": checksum(self._obs)}

    def restore(self, state: dict[str, Any]) -> np.ndarray:
        """Replay every env from its seeded reset, all in lockstep: env ``i`` is reset when the
        steps left equal its history's length, and steps a no-op before. CheckpointError if a
        replay ends a different number of games than the saved run did."""
        saved = state["envs"]
        if len(saved) != self.num_envs:
            raise CheckpointError(
                f"checkpoint has {len(saved)} envs but this run has {self.num_envs}; "
                "resume with the run's own num_envs"
            )
        if any("segment" not in env or "ended" not in env for env in saved):
            raise CheckpointError(
                "the checkpoint's env state is not an Atari env's; resume with the run's own env"
            )
        self.seed = int(state["seed"])
        space = self.single_action_space
        histories = [saved_actions(space, i, env["actions"]) for i, env in enumerate(saved)]
        self.segment = [int(env["segment"]) for env in saved]
        longest = max(len(h) for h in histories)
        begin = [longest - len(h) for h in histories]  # the step at which each env is reset
        frames, lives = self._reset(list(range(self.num_envs)), full=True)
        ended = np.zeros(self.num_envs, dtype=np.int64)
        score = np.zeros(self.num_envs)
        length = np.zeros(self.num_envs, dtype=np.int64)
        actions = np.zeros(self.num_envs, dtype=np.int64)
        for k in range(longest + 1):
            starting = [i for i in range(self.num_envs) if begin[i] == k and k > 0]
            if starting:
                frames, reset_lives = self._reset(starting)
                lives[starting] = reset_lives[starting]
            if k == longest:
                break
            active = np.array([k >= b for b in begin])
            for i in np.flatnonzero(active):
                actions[i] = histories[i][k - begin[i]]
            actions[~active] = 0
            frames, raw, game_over, time_out, info = self.native.step(actions)
            lives = info["lives"].astype(np.int64)
            done = (game_over | time_out) & active
            score = np.where(active, score + raw, 0.0)
            length = np.where(active, length + 1, 0)
            ended += done
            score[done], length[done] = 0.0, 0
        expected = np.array([int(env["ended"]) for env in saved])
        if (ended != expected).any():
            i = int(np.flatnonzero(ended != expected)[0])
            raise CheckpointError(
                f"replaying env {i} finished {ended[i]} games where the run finished {expected[i]}: "
                "the emulator did not repeat the run (or the checkpoint was edited), so it cannot "
                "be resumed exactly"
            )
        self.ended = expected.tolist()
        self.episode_index = [int(env["episode"]) for env in saved]
        self.episode_return, self.episode_length, self.lives = score, length, lives
        self.log.rebuild(histories, np.zeros(self.num_envs, dtype=np.int64))
        self._obs = self._view(frames)
        self.exact = checksum(self._obs) == state.get("obs_checksum")
        return self._obs

    def close(self) -> None:
        self.native.close()


def screen_frames(
    game: AtariGame, policy: Callable[[np.ndarray], np.ndarray], seed: int
) -> Iterator[tuple[np.ndarray, float]]:
    """One whole game, as ``(RGB frame, raw reward)`` per step, ``policy`` acting on the
    preprocessed observations (a batch of one). A second emulator with the same seed and
    actions renders it full-size in colour; the two must agree on every reward and life."""
    game = game.for_evaluation()
    envs, screen = game.vector(1, seed), game.screen().vector(1, seed)

    def picture(frames: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(frames[0].transpose(1, 2, 0))

    try:
        obs, frames = envs.reset(), screen.reset()
        yield picture(frames), 0.0
        while True:
            actions = policy(obs)
            obs, rewards, _, _, _, done = envs.step(actions)
            frames, shown_rewards, _, _, final, shown = screen.step(actions)
            if (rewards != shown_rewards).any() or (envs.lives != screen.lives).any():
                raise RuntimeError("the screen's emulator did not follow the agent's game")
            if done.returns:
                yield picture(final), float(rewards[0])
                return
            yield picture(frames), float(rewards[0])
    finally:
        envs.close()
        screen.close()
