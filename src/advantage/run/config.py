"""Configs: one dataclass per algorithm, presets from YAML files, typed ``--set`` overrides.

Every field is declared with :func:`hp`, which carries its one-line explanation; the
CLI's ``--help`` and ``advantage list`` read them from there, so docs and code agree.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import math
import types
import typing
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from advantage.envs.make import env_module
from advantage.errors import UsageError

MAX_SEED = 2**32 - 1  # NumPy's global generator takes seeds below 2^32
MAX_STEPS = 10**12
# fields that do not change what a run learns: runs that differ only in these are seeds of one
# config (``advantage plot``), and a resumed run may change any of them but the seed
BOOKKEEPING = frozenset({
    "seed", "total_steps", "checkpoint_every", "keep_checkpoints", "device", "torch_threads",
    "env_threads", "eval_every", "eval_episodes",
})  # fmt: skip


def hp(default: Any, help: str) -> Any:
    """A config field with its default and its one-line explanation."""
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata={"help": help})
    return dataclasses.field(default=default, metadata={"help": help})


@dataclass
class RunConfig:
    """What every algorithm's config has: the task, the budget and the bookkeeping."""

    env: str = hp("CartPole-v1", "Gymnasium id, or package.module:ClassName of a gymnasium.Env")
    env_kwargs: dict = hp({}, "keyword arguments for the env constructor, e.g. {map_name: 8x8}")
    max_episode_steps: int | None = hp(
        None, "time limit (truncation); replaces a registered id's own, is added to an Env class"
    )
    seed: int = hp(0, "seeds network init, action sampling and every env episode")
    total_steps: int = hp(100_000, "environment steps to train for (summed over parallel envs)")
    device: str = hp("auto", "auto | cpu | cuda; auto keeps small MLPs on the CPU, where they are fastest")
    eval_episodes: int = hp(10, "deterministic evaluation episodes at the end of training (0: none)")
    action_mask: str = hp(
        "auto",
        "auto: a Dict observation's 'action_mask' key masks invalid actions | info: the env's "
        "info['action_mask'] does | none: no masking (the key is an observation like the others)",
    )
    eval_every: int = hp(
        0, "env steps between evaluations during training (eval_episodes each, to evaluations.csv; 0: none)"
    )
    checkpoint_every: int = hp(0, "env steps between checkpoints; 0 means 10 per run")
    keep_checkpoints: bool = hp(
        False, "also keep each checkpoint as checkpoints/step-N.safetensors (to evaluate across training)"
    )
    torch_threads: int = hp(
        1,
        "torch CPU threads (0: one per core); 1 is fastest for small networks and for runs sharing "
        "the cores; "
        "SAC/TD3/DDPG's 256-wide ones gain from 2 on an idle 2-core machine (1.3-1.5x)",
    )
    matmul_precision: str = hp(
        "highest",
        "float32 matmuls: highest (IEEE) | high (TF32 on NVIDIA GPUs) | medium (bfloat16 products "
        "summed in float32, on GPUs and on CPUs with AMX or AVX512-BF16)",
    )
    # Atari preprocessing (ALE game ids; advantage.envs.atari), Mnih et al. 2015 / Machado et al. 2018
    noop_max: int = hp(30, "Atari: up to noop_max - 1 random no-ops after each reset (0: none)")
    frame_skip: int = hp(4, "Atari: emulator frames per action")
    max_pool: bool = hp(True, "Atari: max-pool the last two frames of each action (flickering sprites)")
    screen_size: int = hp(84, "Atari: frames resized to screen_size x screen_size")
    grayscale: bool = hp(True, "Atari: grey frames (false: RGB)")
    frame_stack: int = hp(4, "Atari: the observation is the last frame_stack frames")
    episodic_life: bool = hp(True, "Atari: a lost life ends the training episode, not the game")
    fire_reset: bool = hp(True, "Atari: press FIRE after each reset in games that have it")
    clip_rewards: bool = hp(True, "Atari: train on sign(reward); scores are logged raw")
    repeat_action_probability: float | None = hp(
        None, "Atari: sticky actions; None: the id's own (0.25 for v5 ids, 0 for v4 ones)"
    )
    full_action_space: bool = hp(False, "Atari: all 18 joystick actions (false: the game's minimal set)")
    max_frames: int = hp(108_000, "Atari: truncate a game at this many emulator frames (30 min)")
    env_threads: int = hp(0, "Atari: threads stepping the emulators (0: one per core, at most num_envs)")

    def __post_init__(self) -> None:
        """The checks every run's fields need; each algorithm's config adds its own after these."""
        env_module(self.env)  # the name's form; nothing is imported here
        if not all(isinstance(k, str) and k.isidentifier() for k in self.env_kwargs):
            raise UsageError(
                f"env_kwargs keys must be argument names, got {sorted(map(str, self.env_kwargs))}"
            )
        if not 0 <= self.seed <= MAX_SEED:
            raise UsageError(f"seed must lie in [0, {MAX_SEED}] (2^32 - 1), got {self.seed}")
        if not 0 < self.total_steps <= MAX_STEPS:
            raise UsageError(f"total_steps must lie in [1, {MAX_STEPS:.0e}], got {self.total_steps:g}")
        if self.max_episode_steps is not None and not 1 <= self.max_episode_steps <= MAX_STEPS:
            raise UsageError(
                f"max_episode_steps must lie in [1, {MAX_STEPS:.0e}] (or None), got {self.max_episode_steps}"
            )
        for name in ("eval_episodes", "eval_every", "checkpoint_every", "noop_max", "env_threads"):
            if getattr(self, name) < 0:
                raise UsageError(f"{name} must be 0 or more, got {getattr(self, name)}")
        if self.action_mask not in ("auto", "info", "none"):
            raise UsageError(f"action_mask must be auto, info or none, got '{self.action_mask}'")
        if self.eval_every and not self.eval_episodes:
            raise UsageError(
                "eval_every evaluates eval_episodes episodes each time; set eval_episodes to 1 or more"
            )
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

    def check_network(self) -> None:
        """``hidden_sizes`` (and ``activation``, where a config has one) of the MLPs it builds."""
        if self.hidden_sizes and min(self.hidden_sizes) < 1:
            widths = list(self.hidden_sizes)
            raise UsageError(
                f"hidden_sizes must be positive widths, e.g. [64, 64] ([] for linear heads), got {widths}"
            )
        activation = getattr(self, "activation", "relu")
        if activation not in ("tanh", "relu"):
            raise UsageError(f"activation must be tanh or relu, got '{activation}'")

    def require_positive(self, *names: str) -> None:
        """UsageError naming the first of ``names`` that is not > 0."""
        for name in names:
            if getattr(self, name) <= 0:
                raise UsageError(f"{name} must be positive, got {getattr(self, name)}")


def config_fields(cls: type) -> list[tuple[str, Any, Any, str]]:
    """(name, type, default, help) for each field of a config dataclass."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        out.append((f.name, hints[f.name], default, f.metadata.get("help", "")))
    return out


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def coerce(name: str, tp: Any, value: Any) -> Any:
    """Check ``value`` against the annotation ``tp``; ints are accepted for floats, lists for tuples."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return coerce(name, arg, value)
            except UsageError:
                pass
        raise UsageError(f"{name} must be {_type_name(tp)}, got {value!r}")
    if origin is tuple or tp is tuple:
        if not isinstance(value, list | tuple):
            raise UsageError(f"{name} must be a list such as [64, 64], got {value!r}")
        (item,) = typing.get_args(tp)[:1] or (Any,)
        return tuple(coerce(name, item, v) for v in value)
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is float:
        number = None
        if isinstance(value, int | float) and not isinstance(value, bool):
            number = float(value) if abs(value) < 1e308 else math.inf
        elif isinstance(value, str):  # YAML 1.1 reads "1e-3" (no dot) as a string
            try:
                number = float(value)
            except ValueError:
                pass
        if number is not None:
            if not math.isfinite(number):
                raise UsageError(f"{name} must be a finite number (e.g. 1e9 for 'no limit'), got {value!r}")
            return number
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, str):  # "1e6" (YAML 1.1 reads it as a string)
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is dict or origin is dict:
        if isinstance(value, dict):
            return value
    raise UsageError(f"{name} must be {_type_name(tp)}, got {value!r}")


def apply_overrides(config: Any, overrides: dict[str, Any], source: str) -> Any:
    """A copy of ``config`` with ``overrides`` checked and applied; ``source`` names them in errors."""
    known = {name: tp for name, tp, _, _ in config_fields(type(config))}
    changes = {}
    for key, value in overrides.items():
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise UsageError(
                f"unknown hyperparameter '{key}' in {source}{hint}; `advantage train ALGO --help` lists them"
            )
        changes[key] = coerce(key, known[key], value)
    return dataclasses.replace(config, **changes)


def resolve_config(
    config_cls: type, algo: str, env: str, layers: list[tuple[dict[str, Any], str]], preset: bool = True
) -> Any:
    """The one way a run's config is put together (the CLI and the Python API both use it):
    the defaults ← the tuned preset of ``algo`` for ``env`` (unless ``preset`` is off) ← each
    ``(overrides, source)`` of ``layers`` in turn, every value checked; ``source`` names it in errors."""
    tuned = preset_for(algo, env) if preset else {}
    cfg = apply_overrides(config_cls(), {"env": env} | tuned, f"the {algo} preset for {env}")
    for overrides, source in layers:
        cfg = apply_overrides(cfg, overrides, source)
    return cfg


def config_from_json(config_cls: type, saved: dict[str, Any]) -> Any:
    """Rebuild a config saved as JSON (which turned tuples into lists), checking every value."""
    types = {name: tp for name, tp, _, _ in config_fields(config_cls)}
    unknown = set(saved) - set(types)
    if unknown:
        raise UsageError(f"saved config has fields this version does not know: {', '.join(sorted(unknown))}")
    return config_cls(**{k: coerce(k, types[k], v) for k, v in saved.items()})


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["clip_range=0.1", "hidden_sizes=[128,128]"]`` → typed values (YAML syntax)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--set takes KEY=VALUE, got '{item}'; e.g. --set clip_range=0.1")
        try:
            out[key.strip()] = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError:
            raise UsageError(
                f"cannot parse the value in --set {item}; write it in YAML, e.g. [64, 64]"
            ) from None
    return out


def load_yaml_file(path: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError:
        raise UsageError(f"config file {path} is not a text file; write it in YAML") from None
    except OSError as exc:
        raise UsageError(f"cannot read config file {path} ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise UsageError(f"config file {path} is not valid YAML ({where}{problem})") from None
    if not isinstance(data, dict):
        raise UsageError(f"config file {path} must be a mapping of hyperparameter: value")
    return data


def preset_for(algo: str, env: str) -> dict[str, Any]:
    """The tuned preset of ``algo`` for ``env``: its own entry, else the first pattern that
    matches it (``ALE/*`` covers every Atari game), else none."""
    tuned = presets(algo)
    if env in tuned:
        return tuned[env]
    return next((v for k, v in tuned.items() if "*" in k and fnmatch.fnmatchcase(env, k)), {})


def presets(algo: str) -> dict[str, dict[str, Any]]:
    """Tuned presets of an algorithm: {env id: {hyperparameter: value}} from presets/ALGO.yaml."""
    file = resources.files("advantage") / "presets" / f"{algo}.yaml"
    if not file.is_file():
        return {}
    return yaml.safe_load(file.read_text()) or {}
