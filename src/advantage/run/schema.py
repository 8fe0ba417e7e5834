"""What a training checkpoint must hold, checked before a run is built from it.

A checkpoint's digest only proves that the file is whole; anyone can edit one and compute
the digest again. So every load path (``advantage eval``, ``advantage train --resume``,
``Model.load``) reads a checkpoint through :func:`read_checkpoint`, which treats it as
untrusted data:

1. the file itself (:func:`~advantage.run.checkpoint.load_checkpoint`: header bounds, the
   digest, the format);
2. the metadata against a schema: each algorithm module's ``META`` (built here with
   :func:`training_meta`), which names every key, its type and range, and checks the RNG
   states by loading them into fresh generators;
3. the config, through the same typed checks as ``--set`` (and each config's own ranges);
4. the environment: a name that would import a module passes only if the user named that
   module too (:func:`~advantage.envs.make.trusted_env`);
5. sizes, before anything is allocated: as many env states as ``num_envs``, a replay no larger
   than ``buffer_size``, hidden layers no larger than the numbers the file holds; every float
   tensor finite.

Then :func:`restore_checked` compares the tensors with those of a freshly built learner (names,
dtypes, shapes) before putting any of them in place. Whatever fails is one
:class:`~advantage.errors.CheckpointError` line.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from advantage import algos
from advantage.errors import CheckpointError, TrainingError, UsageError, one_line

Spec = Callable[[Any, str], None]
EDITED = "the file was edited or not written by advantage; use a checkpoint an advantage run wrote"


def _fail(where: str, what: str) -> None:
    raise CheckpointError(f"checkpoint field '{where}' {what}; {EDITED}")


def _short(value: Any) -> str:
    return one_line(repr(value), 40)


# ------------------------------------------------------------------------ the spec language
def count(value: Any, where: str) -> None:
    """A whole number ≥ 0 (not a bool)."""
    if type(value) is not int or value < 0:
        _fail(where, f"must be a whole number 0 or more, got {_short(value)}")


def real(value: Any, where: str) -> None:
    """A finite number."""
    if type(value) not in (int, float) or not math.isfinite(value):
        _fail(where, f"must be a finite number, got {_short(value)}")


def text(value: Any, where: str) -> None:
    if not isinstance(value, str):
        _fail(where, f"must be a string, got {_short(value)}")


def anything(value: Any, where: str) -> None:
    """Checked elsewhere (e.g. config values, by the config's own types)."""


def nullable(spec: Spec) -> Spec:
    def check(value: Any, where: str) -> None:
        if value is not None:
            spec(value, where)

    return check


def items(spec: Spec, max_len: int | None = None) -> Spec:
    """A list whose every item meets ``spec``."""

    def check(value: Any, where: str) -> None:
        if not isinstance(value, list):
            _fail(where, f"must be a list, got {_short(value)}")
        if max_len is not None and len(value) > max_len:
            _fail(where, f"must have at most {max_len} items, has {len(value)}")
        for i, item in enumerate(value):
            spec(item, f"{where}[{i}]")

    return check


def mapping(spec: Spec) -> Spec:
    """An object with any keys, whose every value meets ``spec``."""

    def check(value: Any, where: str) -> None:
        if not isinstance(value, dict):
            _fail(where, f"must be an object, got {_short(value)}")
        for key, item in value.items():
            spec(item, f"{where}.{key}")

    return check


def optional(spec: Spec) -> Spec:
    """A key of a :func:`record` that may be absent (it meets ``spec`` where present)."""

    def check(value: Any, where: str) -> None:
        spec(value, where)

    check.optional = True  # type: ignore[attr-defined]
    return check


def record(**fields: Spec) -> Spec:
    """An object with exactly these keys (less the :func:`optional` ones), each meeting its spec."""
    required = {key for key, spec in fields.items() if not getattr(spec, "optional", False)}

    def check(value: Any, where: str) -> None:
        if not isinstance(value, dict):
            _fail(where or "(metadata)", f"must be an object, got {_short(value)}")
        missing, unknown = sorted(required - set(value)), sorted(set(value) - set(fields))
        if missing:
            _fail(f"{where}.{missing[0]}".lstrip("."), "is missing")
        if unknown:
            _fail(f"{where}.{one_line(unknown[0], 40)}".lstrip("."), "is not one advantage writes")
        for key, spec in fields.items():
            if key in value:
                spec(value[key], f"{where}.{key}".lstrip("."))

    return check


def accepted_by(load: Callable[[Any], None], what: str) -> Spec:
    """Valid if ``load(value)`` (e.g. into a fresh generator) raises nothing."""

    def check(value: Any, where: str) -> None:
        try:
            load(value)
        except (TypeError, ValueError, KeyError, IndexError, OverflowError, AttributeError):
            _fail(where, f"is not {what}")

    return check


# ------------------------------------------------------------------- the shared fields
def _python_rng(value: Any) -> None:
    version, state, gauss = value
    if not (gauss is None or type(gauss) is float) or type(version) is not int:
        raise TypeError
    random.Random().setstate((version, tuple(state), gauss))


def _numpy_rng(value: Any) -> None:
    name, keys, pos, has_gauss, cached = value
    if not (type(pos) is int and type(has_gauss) is int and type(cached) in (int, float)):
        raise TypeError
    np.random.RandomState().set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))


def _bit_generator(value: Any) -> None:
    if not isinstance(value, dict) or value.get("bit_generator") != "PCG64":
        raise ValueError
    np.random.PCG64().state = value


TORCH_RNG = record(
    python=accepted_by(_python_rng, "a Python random state"),
    numpy=accepted_by(_numpy_rng, "a NumPy MT19937 state"),
)
BIT_GENERATOR = accepted_by(_bit_generator, "a NumPy PCG64 state")
ENV_STATE = record(
    seed=count,
    # shapes: VecEnv.restore; an Atari env's seeding and finished games: AtariVecEnv.restore
    envs=items(
        record(episode=count, actions=items(anything), segment=optional(count), ended=optional(count))
    ),
    obs_checksum=text,
    rank_checksums=optional(items(text)),  # a DD-PPO run's, one per rank (distributed.whole_env_state)
)


def _run(value: Any, where: str) -> None:
    from advantage.run.run import WINDOW

    record(
        returns=items(real, WINDOW),
        lengths=items(count, WINDOW),
        metrics=optional(mapping(items(real, WINDOW))),
        episodes=count,
        best_return=nullable(real),
        elapsed_s=real,
    )(value, where)
    if len(value["returns"]) != len(value["lengths"]):
        _fail(f"{where}.lengths", "must have one length per return")


def training_meta(**family: Spec) -> Spec:
    """The schema of a training checkpoint's metadata: the fields every run writes, and a family's."""
    return record(
        format=text,
        version=count,
        algo=text,
        config=mapping(anything),
        step=count,
        iteration=count,
        env_state=ENV_STATE,
        run=nullable(_run),
        **family,
    )


# ------------------------------------------------------------------------ the load paths
@dataclass(frozen=True)
class Named:
    """The modules the user named when loading: the only ones a checkpoint may have advantage import.

    ``env`` and ``encoder`` are what the user gave (None: nothing); ``env_how`` and ``encoder_how``
    show how to name them, with NAME where the name goes, e.g. ``advantage eval RUN --env NAME``.
    """

    env: str | None = None
    encoder: str | None = None
    env_how: str = "--env NAME"
    encoder_how: str = "--encoder NAME"


def read_checkpoint(
    path: Path, named: Named = Named()
) -> tuple[Any, Any, dict[str, torch.Tensor], dict[str, Any]]:
    """(algorithm module, config, tensors, meta) of a checkpoint that passed every check
    that needs nothing built; ``named``: what the user named (see module docstring)."""
    from advantage.run.checkpoint import load_checkpoint

    tensors, meta = load_checkpoint(path)
    module = _algorithm(meta.get("algo"), f"checkpoint {path}")
    module.META(meta, "")
    cfg = _trusted_config(module, meta["algo"], meta["config"], named, f"checkpoint {path}")
    if len(meta["env_state"]["envs"]) != cfg.num_envs:
        _fail("env_state.envs", f"must hold one state per env (num_envs = {cfg.num_envs})")
    replay = meta.get("replay")
    if replay is not None and not replay["pos"] <= replay["size"] <= cfg.buffer_size:
        _fail("replay", f"must satisfy pos <= size <= buffer_size ({cfg.buffer_size:,})")
    _check_network_size(cfg, tensors, path)
    for name, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"checkpoint {path} holds NaN or infinite values in '{name}'; {EDITED}")
    return module, cfg, tensors, meta


def read_run_config(folder: Path, named: Named = Named()) -> tuple[str, Any, Any]:
    """(algorithm, module, config) of a run folder's ``config.json``, read as untrusted as a
    checkpoint's metadata (a run stopped before its first checkpoint has only this)."""
    where = f"{folder}/config.json"
    try:
        saved = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise CheckpointError(f"{where} cannot be read ({one_line(exc)}); start a new run") from None
    record(algo=text, config=mapping(anything))(saved, "")
    module = _algorithm(saved["algo"], where)
    return saved["algo"], module, _trusted_config(module, saved["algo"], saved["config"], named, where)


def _algorithm(algo: Any, where: str) -> Any:
    if not isinstance(algo, str) or algo not in algos.ALGOS:
        raise CheckpointError(f"{where} names no algorithm advantage has ({_short(algo)}); {EDITED}")
    return algos.get(algo)


def _trusted_config(module: Any, algo: str, config: dict, named: Named, where: str) -> Any:
    """The saved config, checked like ``--set`` values; its env and encoder only if they import
    nothing the user did not name."""
    from advantage.envs.make import trusted_env
    from advantage.nets.encoders import trusted_encoder
    from advantage.run.config import config_from_json

    try:
        cfg = config_from_json(module.Config, config)
    except UsageError as exc:
        raise CheckpointError(f"{where} has a config advantage cannot use ({exc}); {EDITED}") from None
    trusted_env(cfg.env, named.env, named.env_how.replace("ALGO", algo))
    if hasattr(cfg, "encoder"):
        trusted_encoder(cfg.encoder, named.encoder, named.encoder_how.replace("ALGO", algo))
    return cfg


def _check_network_size(cfg: Any, tensors: dict[str, torch.Tensor], path: Path) -> None:
    """Refuse hidden layers or a memory larger than the file could hold, before a network is
    allocated.

    A network with hidden widths h_1..h_k has at least Σ h_i h_(i+1) + Σ h_i parameters (its
    hidden weights and biases), a memory of size H at least 3 H² (a GRU's recurrent weights; an
    LSTM's are 4 H², a transformer block's 12 H²), and every network a run trains is saved in its checkpoint.
    """
    sizes = getattr(cfg, "hidden_sizes", ())
    least = sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True)) + sum(sizes)
    what = f"hidden_sizes {list(sizes)}"
    if getattr(cfg, "memory", "none") != "none":
        least += 3 * cfg.memory_size**2
        what += f" and memory_size {cfg.memory_size}"
    held = sum(t.numel() for t in tensors.values() if t.is_floating_point())
    if least > held:
        raise CheckpointError(
            f"checkpoint {path} has a config whose {what} need at least {least:,} "
            f"parameters, but the file holds only {held:,} numbers; {EDITED}"
        )


def expected_tensors(module: Any, learner: Any, meta: dict[str, Any]) -> dict[str, tuple[torch.dtype, tuple]]:
    """Name → (dtype, shape) of every tensor a checkpoint of ``learner`` (freshly built) has,
    with the replay buffer's rows as many as ``meta`` says (none if it has no replay)."""
    fresh, _ = module.checkpoint(learner)
    expected = {k: (v.dtype, tuple(v.shape)) for k, v in fresh.items() if not k.startswith("replay.")}
    if meta.get("replay") is not None:
        rows = meta["replay"]["size"]
        for name, array in learner.replay.arrays.items():
            dtype = torch.from_numpy(array[:0]).dtype
            held = rows if len(array) == learner.replay.capacity else len(array)  # FrameReplay's own rings
            expected[f"replay.{name}"] = (dtype, (held, *array.shape[1:]))
    return expected


def restore_checked(
    module: Any, learner: Any, tensors: dict[str, torch.Tensor], meta: dict[str, Any]
) -> None:
    """``module.restore`` after checking every tensor against a fresh learner's; one line on failure."""
    expected = expected_tensors(module, learner, meta)
    for name in sorted(set(tensors) | set(expected)):
        if name not in tensors:
            raise CheckpointError(f"checkpoint lacks tensor '{name}' that this config needs; {EDITED}")
        if name not in expected:
            raise CheckpointError(
                f"checkpoint holds tensor '{one_line(name, 60)}' that no {meta['algo']} run with its config "
                f"writes; {EDITED}"
            )
        t, (dtype, shape) = tensors[name], expected[name]
        if t.dtype != dtype or tuple(t.shape) != shape:
            raise CheckpointError(
                f"checkpoint tensor '{name}' is {str(t.dtype)[6:]} {list(t.shape)}, but its config needs "
                f"{str(dtype)[6:]} {list(shape)}; {EDITED}"
            )
    with_checks(lambda: module.restore(learner, tensors, meta))


def with_checks(load: Callable[[], Any]) -> Any:
    """Run ``load`` (a restore from checked data); what the schema cannot foresee (an env whose
    replay of the saved actions fails) is one CheckpointError line too."""
    try:
        return load()
    except (UsageError, TrainingError):
        raise
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, OverflowError) as exc:
        raise CheckpointError(
            f"checkpoint does not fit its run ({type(exc).__name__}: {one_line(exc)}); {EDITED}"
        ) from None
