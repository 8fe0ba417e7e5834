"""The run's part of every config, presets from YAML files, typed ``--set`` overrides.

A config is made of parts (:mod:`advantage.core.parts`); every field is declared with
:func:`~advantage.core.parts.hp`, which carries its one-line explanation; the CLI's ``--help``
and ``advantage list`` read them from there, so docs and code agree.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import yaml

from advantage.core.parts import MAX_STEPS, apply, hp
from advantage.envs.atari import AtariPart
from advantage.envs.make import TaskPart
from advantage.envs.multiagent import AgentsPart
from advantage.errors import UsageError
from advantage.nets.part import NetPart

MAX_SEED = 2**32 - 1  # NumPy's global generator takes seeds below 2^32
# fields that do not change what a run learns: runs that differ only in these are seeds of one
# config (``advantage plot``), and a resumed run may change any of them but the seed
BOOKKEEPING = frozenset({
    "seed", "total_steps", "checkpoint_every", "keep_checkpoints", "device", "torch_threads",
    "env_async", "env_threads", "env_workers", "eval_every", "eval_episodes", "track", "track_project",
})  # fmt: skip


class Config(Protocol):
    """What every algorithm's config has: the run, the task, Atari's preprocessing, the network
    (both None where the algorithm has none: tabular Q-learning) and the view of a multi-agent env's
    agents (None where the algorithm trains one agent: the off-policy ones)."""

    run: RunPart
    task: TaskPart
    atari: AtariPart | None
    net: NetPart | None
    agents: AgentsPart | None
    num_envs: int


@dataclass
class RunPart:
    """The run: its seed, its budget, where it computes and what it keeps."""

    seed: int = hp(0, "seeds network init, action sampling and every env episode")
    total_steps: int = hp(100_000, "environment steps to train for (summed over parallel envs)")
    device: str = hp("auto", "auto | cpu | cuda; auto keeps small MLPs on the CPU, where they are fastest")
    eval_episodes: int = hp(10, "deterministic evaluation episodes at the end of training (0: none)")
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
    track: str = hp(
        "",
        "experiment trackers to log to as well: wandb, mlflow or wandb,mlflow (each configured by its "
        "own settings: WANDB_MODE, MLFLOW_TRACKING_URI, ...); a resumed run goes on in the same tracked run",
    )
    track_project: str = hp("advantage", "the W&B project and the MLflow experiment of the tracked run")
    matmul_precision: str = hp(
        "highest",
        "float32 matmuls: highest (IEEE) | high (TF32 on NVIDIA GPUs) | medium (bfloat16 products "
        "summed in float32, on GPUs and on CPUs with AMX or AVX512-BF16)",
    )

    def __post_init__(self) -> None:
        if not 0 <= self.seed <= MAX_SEED:
            raise UsageError(f"seed must lie in [0, {MAX_SEED}] (2^32 - 1), got {self.seed}")
        if not 0 < self.total_steps <= MAX_STEPS:
            raise UsageError(f"total_steps must lie in [1, {MAX_STEPS:.0e}], got {self.total_steps:g}")
        for name in ("eval_episodes", "eval_every", "checkpoint_every"):
            if getattr(self, name) < 0:
                raise UsageError(f"{name} must be 0 or more, got {getattr(self, name)}")
        unknown = [t for t in self.track.split(",") if t.strip() and t.strip() not in ("wandb", "mlflow")]
        if unknown:
            raise UsageError(f"track names wandb and/or mlflow (comma-separated), not {', '.join(unknown)}")
        if self.eval_every and not self.eval_episodes:
            raise UsageError(
                "eval_every evaluates eval_episodes episodes each time; set eval_episodes to 1 or more"
            )


def resolve_config(
    config_cls: type, algo: str, env: str, layers: list[tuple[dict[str, Any], str]], preset: bool = True
) -> Any:
    """The one way a run's config is put together (the CLI and the Python API both use it):
    the defaults ← the tuned preset of ``algo`` for ``env`` (unless ``preset`` is off) ← each
    ``(overrides, source)`` of ``layers`` in turn, every value checked; ``source`` names it in errors."""
    tuned = preset_for(algo, env) if preset else {}
    cfg = apply(config_cls(), {"env": env} | tuned, f"the {algo} preset for {env}")
    for overrides, source in layers:
        cfg = apply(cfg, overrides, source)
    return cfg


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
