"""Turning a user's environment name into environments, with errors that say what to do.

One syntax names an environment everywhere (CLI, config files, Python):

- a registered Gymnasium id: ``CartPole-v1``, ``Hopper-v5``;
- ``package.module:ClassName``: a ``gymnasium.Env`` subclass, constructed with the
  ``env_kwargs`` of the config;
- ``package.module:Id-v0``: Gymnasium's form, which imports ``package.module`` (where the id
  is registered) and makes the id;
- ``package.module``: a PettingZoo environment module (``mpe2.simple_spread_v3``), whose
  ``parallel_env`` is made, its agents stepped as rows (:mod:`advantage.envs.multiagent`).

The last three import a module, and importing a module runs its code. A name read from a
checkpoint or a run folder is therefore never imported on its own: :func:`trusted_env`
lets it through only when the user names the same module themselves (``--env`` on the
command line, ``env=`` in Python). Registered ids need no import beyond what is already
loaded, so checkpoints of them load as they are.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.core.parts import MAX_STEPS, hp
from advantage.core.spaces import MASK_KEY
from advantage.envs import babyai, multiagent
from advantage.envs.atari import AtariGame, AtariPart, atari_game
from advantage.envs.multiagent import AgentsPart, PettingZoo
from advantage.envs.pointnav import POINTNAV_ID, PointNav
from advantage.envs.selfplay import TurnGame
from advantage.envs.vec import vector_env
from advantage.envs.workers import WorkerVecEnv
from advantage.errors import UsageError, one_line

FORMS = (
    "a registered Gymnasium id (`advantage list --envs`), package.module:ClassName, package.module:Id-v0 "
    "or a PettingZoo module (package.module)"
)


def shown(name: str, limit: int = 80) -> str:
    """``name`` as an error message may print it: one line, escaped, not too long."""
    text = ascii(name)[1:-1] if not name.isprintable() or not name.isascii() else name
    return text if len(text) <= limit else text[: limit - 3] + "..."


def env_module(name: str) -> str | None:
    """The module that ``name`` imports (``package.module`` of ``package.module:Thing``), or None
    for a registered id; UsageError for a name of neither form."""
    if not isinstance(name, str) or not name.strip():
        raise UsageError(f"an environment name must be {FORMS}, got {name!r}")
    if multiagent.is_module_name(name):
        return name
    if ":" not in name:
        return None
    module, _, rest = name.partition(":")
    if ":" in rest or not rest:
        raise UsageError(f"environment '{shown(name)}' is not of the form package.module:Name; use {FORMS}")
    if not all(part.isidentifier() and part.isascii() for part in module.split(".")):
        raise UsageError(
            f"'{shown(module)}' in environment '{shown(name)}' is not a module name; use {FORMS}"
        )
    return module


def trusted_env(saved: str, named: str | None, how: str) -> None:
    """Refuse an environment read from a checkpoint that would import a module the user did not name.

    ``named`` is what the user gave (None: nothing); ``how`` tells them how to name it, e.g.
    ``--env NAME``. A registered id passes as it is: making it imports nothing new.
    """
    if named is not None and named != saved:
        raise UsageError(f"the checkpoint trains '{shown(saved)}', not '{shown(named)}'; name its own env")
    module = env_module(saved)
    if module is not None and named != saved:
        raise UsageError(
            f"the checkpoint's env '{shown(saved)}' would import module '{shown(module)}', and a checkpoint "
            f"never makes advantage import code on its own; if you trust that module, name it: "
            f"{how.replace('NAME', saved)}"
        )


def _import(module_name: str, name: str) -> Any:
    try:
        return importlib.import_module(module_name)
    except ImportError as exc:
        raise UsageError(
            f"cannot import module '{shown(module_name)}' for env '{shown(name)}' ({exc}); "
            "check the spelling and that the package is installed in this environment"
        ) from None


def resolve_env(name: str) -> type[gym.Env] | None:
    """The class that ``name`` names in ``module:Class`` form, else None (a Gymnasium id).

    Imports the module of ``package.module:Name`` (for ``Id-v0`` its import registers the id).
    """
    module_name = env_module(name)
    if module_name is None:
        return None
    attr = name.partition(":")[2]
    module = _import(module_name, name)
    if not attr.isidentifier():
        return None  # Gymnasium's "module:Env-v0": the import registered the id
    cls = getattr(module, attr, None)
    if cls is None:
        raise UsageError(f"module '{module_name}' has no attribute '{shown(attr)}'; name an Env class in it")
    if not (isinstance(cls, type) and issubclass(cls, gym.Env)):
        raise UsageError(
            f"'{shown(name)}' is not a gymnasium.Env subclass; pass an Env class or a registered id"
        )
    return cls


class FreshEachEpisode(gym.Wrapper):
    """Builds the env anew at each reset after the first, so that an episode depends on its seed
    and actions only. BipedalWalker and CarRacing make their Box2D world once and keep it across
    resets, with its contact and broad-phase state: measured, BipedalWalker's third episode of
    random actions leaves a new env's path with the same seed and actions at its first step, so
    a resumed run, which replays the running episode in a new env, could not be exact
    (LunarLander makes a new world at each reset and needs none of this). A new BipedalWalker
    costs about as much as its reset, which builds the terrain."""

    def __init__(self, make: Callable[[], gym.Env], first: gym.Env):
        super().__init__(first)
        self._make = make
        self._used = False

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        if self._used:
            self.env.close()
            self.env = self._make()
        self._used = True
        return self.env.reset(**kwargs)


KEEP_STATE_ACROSS_EPISODES = ("gymnasium.envs.box2d.bipedal_walker", "gymnasium.envs.box2d.car_racing")


def _keeps_state_across_episodes(env: gym.Env) -> bool:
    return type(env.unwrapped).__module__ in KEEP_STATE_ACROSS_EPISODES


class InfoActionMask(gym.Wrapper):
    """The env's ``info["action_mask"]`` (after every reset and step: which actions are valid in
    the observation it comes with) as the observation's ``action_mask`` key (``action_mask=info``),
    where the policy's heads read it (:func:`advantage.nets.policy.masks_actions`). A Dict
    observation gains the key; any other becomes ``{"obs": observation, "action_mask": flags}``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.action_space
        if isinstance(space, gym.spaces.Discrete):
            self.n = int(space.n)
        elif isinstance(space, gym.spaces.MultiDiscrete) and space.nvec.ndim == 1:
            self.n = int(space.nvec.sum())
        else:
            raise UsageError(
                f"action_mask=info masks Discrete or MultiDiscrete actions; this env's are {space}"
            )
        inner = env.observation_space
        self.is_dict = isinstance(inner, gym.spaces.Dict)
        spaces = dict(inner.spaces) if self.is_dict else {"obs": inner}
        if MASK_KEY in spaces:
            raise UsageError("the env observes an 'action_mask' already; use action_mask=auto to mask by it")
        self.observation_space = gym.spaces.Dict(spaces | {MASK_KEY: gym.spaces.MultiBinary(self.n)})

    def _observe(self, obs: Any, info: Any) -> dict[str, Any]:
        mask = info.get(MASK_KEY) if isinstance(info, dict) else None
        if mask is None or np.size(mask) != self.n:
            raise UsageError(
                f"action_mask=info, and the env's info holds {'no' if mask is None else 'a wrong-sized'} "
                f"'action_mask' ({self.n} flags, one per action, at every reset and step); give it one, "
                "or set action_mask=auto (an observation key) or none"
            )
        out = dict(obs) if self.is_dict else {"obs": obs}
        out[MASK_KEY] = np.asarray(mask).astype(np.int8).reshape(self.n)
        return out

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        return self._observe(obs, info), info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs, info), reward, terminated, truncated, info


def env_factory(
    name: str,
    env_kwargs: dict[str, Any] | None = None,
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
    atari: AtariPart | None = None,
    mask_from_info: bool = False,
    agents: AgentsPart | None = None,
) -> Callable[[], gym.Env] | AtariGame | PointNav | PettingZoo | TurnGame:
    """A zero-argument function making one environment, or for an Atari game id the
    :class:`~advantage.envs.atari.AtariGame` its native vector env is built from (with the
    preprocessing fields ``atari``), or for a PettingZoo module its
    :class:`~advantage.envs.multiagent.PettingZoo` maker (the agents seen as ``agents`` says; None:
    the algorithm trains one agent, and refuses it); raises UsageError for a bad name.
    ``mask_from_info``: the env's ``info["action_mask"]`` becomes an observation key
    (:class:`InfoActionMask`).

    Makes one environment right away so that an unknown id or a bad keyword fails here,
    before any run folder exists.
    """
    if multiagent.is_module_name(name):
        if agents is None:
            raise UsageError(
                f"'{shown(name)}' is a multi-agent (PettingZoo) env, which the on-policy algorithms train "
                "(ppo, a2c, a3c, npg, trpo, reinforce); this one trains a single agent"
            )
        if mask_from_info:
            raise UsageError("a PettingZoo env's masks are observation keys: leave action_mask at auto")
        return multiagent.pettingzoo_maker(name, env_kwargs or {}, max_episode_steps, agents)
    game = atari_game(name, env_kwargs or {}, max_episode_steps, atari)
    if game is not None or name == POINTNAV_ID:
        if mask_from_info:
            raise UsageError(f"{name} gives no info['action_mask']; leave action_mask at auto")
    if game is not None:
        return game
    if name == POINTNAV_ID:  # its own vector env, which casts every env's depth at once
        steps = {"max_steps": max_episode_steps} if max_episode_steps is not None else {}
        return PointNav.of(dict(env_kwargs or {}) | steps | {"render_mode": render_mode})
    kwargs = dict(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    cls = resolve_env(name)
    env_id = name.partition(":")[2] if cls is None and ":" in name else name  # the import registered it
    grid = babyai.is_minigrid(name)
    own = {k: kwargs.pop(k) for k in babyai.OWN_KEYWORDS if k in kwargs} if grid else {}
    if grid:
        babyai.register()
    registers = env_module(name) if cls is None else None
    make = GymMaker(env_id, cls, kwargs, max_episode_steps, registers, own if grid else None, mask_from_info)
    try:
        env = make()
        if mask_from_info:  # the mask comes with the first observation: a reset shows it is there
            try:
                env.reset(seed=0)
            finally:
                env.close()
        env.close()
    except UsageError:
        raise
    except gym.error.NameNotFound:
        raise UsageError(_unknown_id_message(env_id)) from None
    except (gym.error.VersionNotFound, gym.error.NamespaceNotFound) as exc:
        raise UsageError(f"{one_line(exc)}; `advantage list --envs` shows the registered ids") from None
    except gym.error.DependencyNotInstalled as exc:
        raise UsageError(
            f"environment '{shown(name)}' needs an extra package ({one_line(exc)}); "
            "for MuJoCo tasks: pip install 'advantage[mujoco]'"
        ) from None
    except gym.error.Error as exc:  # e.g. a malformed id
        raise UsageError(f"environment '{shown(name)}': {shown(one_line(exc), 200)}; use {FORMS}") from None
    except TypeError as exc:
        raise UsageError(
            f"environment '{shown(name)}' rejected its arguments ({one_line(exc)}); fix env_kwargs"
        ) from None
    except Exception as exc:  # the env's own code failed: say where, in one line
        raise UsageError(
            f"making environment '{shown(name)}' failed ({type(exc).__name__}: {one_line(exc)}); "
            "fix the env or its env_kwargs"
        ) from None
    return make


@dataclass(frozen=True)
class GymMaker:
    """Makes one env of a name, as :func:`env_factory` resolved it. Plain data (a class is
    pickled by its import path), so an env worker process (:mod:`advantage.envs.workers`) makes
    its own envs from it, importing only what the name itself imports."""

    env_id: str
    cls: type[gym.Env] | None  # a package.module:ClassName, else None: a registered id
    kwargs: dict[str, Any]
    max_episode_steps: int | None
    registers: str | None  # the module whose import registers env_id (package.module:Id-v0)
    grid: dict[str, Any] | None  # a MiniGrid/BabyAI env: its own keywords (babyai.OWN_KEYWORDS)
    mask_from_info: bool

    def one(self) -> gym.Env:
        if self.cls is not None:
            env = self.cls(**self.kwargs)
            steps = self.max_episode_steps
            return gym.wrappers.TimeLimit(env, steps) if steps is not None else env
        if self.env_id not in gym.registry:  # a fresh worker process: register the id again
            if self.grid is not None:
                babyai.register()
            if self.registers is not None:
                importlib.import_module(self.registers)
        # The passive checker re-validates every step's output; spaces are checked here instead.
        return gym.make(
            self.env_id, max_episode_steps=self.max_episode_steps, disable_env_checker=True, **self.kwargs
        )

    def __call__(self) -> gym.Env:
        env = self.one()
        env = FreshEachEpisode(self.one, env) if _keeps_state_across_episodes(env) else env
        env = babyai.Symbolic(env, **self.grid) if self.grid is not None else env
        return InfoActionMask(env) if self.mask_from_info else env


@dataclass
class TaskPart:
    """The task: which environment, made how, with what time limit and action masking."""

    env: str = hp(
        "CartPole-v1",
        "Gymnasium id, package.module:ClassName of a gymnasium.Env, or a PettingZoo module (package.module)",
    )
    env_kwargs: dict = hp({}, "keyword arguments for the env constructor, e.g. {map_name: 8x8}")
    max_episode_steps: int | None = hp(
        None, "time limit (truncation); replaces a registered id's own, is added to an Env class"
    )
    action_mask: str = hp(
        "auto",
        "auto: a Dict observation's 'action_mask' key masks invalid actions | info: the env's "
        "info['action_mask'] does | none: no masking (the key is an observation like the others)",
    )
    env_workers: int = hp(
        0,
        "processes stepping the envs, each a slice of them: this one and env_workers - 1 others "
        "(0 or 1: this one alone); the same transitions bit for bit, for envs whose step costs more "
        "than a policy's forward pass",
    )
    env_async: bool = hp(
        False,
        "step the envs in two halves, one while the policy acts on the other, all in env_workers "
        "worker processes (on-policy rollouts; deterministic, though not the synchronous run's bits)",
    )

    def __post_init__(self) -> None:
        env_module(self.env)  # the name's form; nothing is imported here
        if not all(isinstance(k, str) and k.isidentifier() for k in self.env_kwargs):
            raise UsageError(
                f"env_kwargs keys must be argument names, got {sorted(map(str, self.env_kwargs))}"
            )
        if self.max_episode_steps is not None and not 1 <= self.max_episode_steps <= MAX_STEPS:
            raise UsageError(
                f"max_episode_steps must lie in [1, {MAX_STEPS:.0e}] (or None), got {self.max_episode_steps}"
            )
        if self.action_mask not in ("auto", "info", "none"):
            raise UsageError(f"action_mask must be auto, info or none, got '{self.action_mask}'")
        if self.env_workers < 0:
            raise UsageError(f"env_workers must be 0 (in this process) or more, got {self.env_workers}")
        if self.env_async and self.env_workers < 1:
            raise UsageError("env_async steps the envs in worker processes: set env_workers to 1 or more")


def training_envs(
    task: TaskPart,
    atari: AtariPart | None,
    num_envs: int,
    seed: int,
    first_env: int = 0,
    rollouts: bool = False,
    agents: AgentsPart | None = None,
) -> Any:
    """The vector env a run trains on: ``num_envs`` envs of the task (env ``first_env`` … of the
    run's whole set), stepped in this process or, from ``task.env_workers`` 2 on, by this process
    and ``env_workers − 1`` worker processes; ``env_async``: by ``env_workers`` worker processes,
    in two halves, which only an on-policy rollout (``rollouts``) steps one at a time. A PettingZoo
    env's agents are seen as ``agents`` says (:func:`env_factory`)."""
    if task.env_async and not rollouts:
        raise UsageError(
            "env_async overlaps the policy's step with the envs' in on-policy rollouts (PPO, A2C, "
            "NPG, TRPO); this algorithm steps all its envs at once: leave env_async false"
        )
    make = env_maker(task, atari, agents=agents)
    if isinstance(make, PettingZoo | TurnGame) and (task.env_async or task.env_workers > 1):
        raise UsageError(
            "a PettingZoo env's copies step in this process: leave env_workers at 0 and env_async off"
        )
    if task.env_async or task.env_workers > 1:
        return WorkerVecEnv(make, num_envs, seed, first_env, task.env_workers, task.env_async)
    return vector_env(make, num_envs, seed, first_env)


def env_maker(
    task: TaskPart, atari: AtariPart | None = None, evaluation: bool = False, agents: AgentsPart | None = None
) -> Callable[[], gym.Env] | AtariGame | PointNav | PettingZoo | TurnGame:
    """:func:`env_factory` of a run's task, Atari preprocessing and view of the agents; ``evaluation``
    plays an Atari game whole, scored raw."""
    make = env_factory(
        task.env,
        task.env_kwargs,
        task.max_episode_steps,
        atari=atari,
        mask_from_info=task.action_mask == "info",
        agents=agents,
    )
    return make.for_evaluation() if evaluation and isinstance(make, AtariGame) else make


def _unknown_id_message(name: str) -> str:
    close = difflib.get_close_matches(name, list(gym.registry), n=3)
    hint = f"did you mean {', '.join(close)}? " if close else ""
    return (
        f"unknown environment '{shown(name)}': {hint}pass a registered Gymnasium id "
        "(`advantage list --envs`) or an Env class as package.module:ClassName"
    )
