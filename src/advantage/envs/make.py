"""Turning a user's environment name into environments, with errors that say what to do.

One syntax names an environment everywhere (CLI, config files, Python):

- a registered Gymnasium id: ``CartPole-v1``, ``Hopper-v5`` (and Gymnasium's own
  ``module:Id-v0`` form, which imports ``module`` and makes the registered id);
- ``package.module:ClassName``: a ``gymnasium.Env`` subclass, constructed with the
  ``env_kwargs`` of the config.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from advantage.errors import UsageError


def resolve_env(name: str) -> type[gym.Env] | None:
    """The class that ``name`` names in ``module:Class`` form, else None (a Gymnasium id)."""
    if ":" not in name:
        return None
    module_name, _, attr = name.partition(":")
    if not attr.isidentifier():
        return None  # Gymnasium's "module:Env-v0": the module registers the id
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise UsageError(
            f"cannot import module '{module_name}' for env '{name}' ({exc}); "
            "check the spelling and that the package is installed in this environment"
        ) from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise UsageError(f"module '{module_name}' has no attribute '{attr}'; name an Env class in it")
    if not (isinstance(cls, type) and issubclass(cls, gym.Env)):
        raise UsageError(f"'{name}' is not a gymnasium.Env subclass; pass an Env class or a registered id")
    return cls


def env_factory(
    name: str,
    env_kwargs: dict[str, Any] | None = None,
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
) -> Callable[[], gym.Env]:
    """A zero-argument function making one environment; raises UsageError for a bad name.

    Makes one environment right away so that an unknown id or a bad keyword fails here,
    before any run folder exists.
    """
    kwargs = dict(env_kwargs or {})
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    cls = resolve_env(name)

    def make() -> gym.Env:
        if cls is not None:
            env = cls(**kwargs)
            if max_episode_steps is not None:
                env = gym.wrappers.TimeLimit(env, max_episode_steps)
            return env
        # The passive checker re-validates every step's output; spaces are checked here instead.
        return gym.make(name, max_episode_steps=max_episode_steps, disable_env_checker=True, **kwargs)

    try:
        make().close()
    except gym.error.NameNotFound:
        raise UsageError(_unknown_id_message(name)) from None
    except gym.error.VersionNotFound as exc:
        raise UsageError(f"{exc}; `advantage list --envs` shows the registered ids") from None
    except gym.error.DependencyNotInstalled as exc:
        raise UsageError(
            f"environment '{name}' needs an extra package ({exc}); "
            "for MuJoCo tasks: pip install 'advantage[mujoco]'"
        ) from None
    except TypeError as exc:
        raise UsageError(f"environment '{name}' rejected its arguments ({exc}); fix env_kwargs") from None
    return make


def _unknown_id_message(name: str) -> str:
    close = difflib.get_close_matches(name, list(gym.registry), n=3)
    hint = f"did you mean {', '.join(close)}? " if close else ""
    return (
        f"unknown environment '{name}': {hint}pass a registered Gymnasium id "
        "(`advantage list --envs`) or an Env class as package.module:ClassName"
    )
