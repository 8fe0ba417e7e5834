"""Configs made of parts: typed fields with their help, and the one table of their names.

An algorithm's config is a dataclass of its own hyperparameters (each declared with :func:`hp`)
and of parts (each declared with :func:`part`): smaller dataclasses owned by the module that reads
them, the run's bookkeeping by ``run/config.py``, the task by ``envs/make.py``, Atari's
preprocessing by ``envs/atari.py``, the network by ``nets/part.py``. A part checks its own fields
in ``__post_init__``; the config checks what ties parts together.

Every leaf has one flat name, its field name, unique across the parts (:func:`keys` refuses a
config where two collide), so ``--set seed=1`` and ``--set run.seed=1`` name the same value, and
the flat files of earlier versions read through the same table (:func:`from_json`).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, TypeVar

from advantage.errors import UsageError

MAX_STEPS = 10**12  # the most env steps a run or an episode may take
C = TypeVar("C")  # a config class's instances
FORMAT = 2  # config_format of a saved config; the flat configs before parts had none (1)


def hp(default: Any, help: str) -> Any:
    """A config field with its default and its one-line explanation."""
    if isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata={"help": help})
    return dataclasses.field(default=default, metadata={"help": help})


def part(cls: type, **defaults: Any) -> Any:
    """A config field holding a part ``cls``, with this config's own ``defaults`` for its fields."""
    return dataclasses.field(default_factory=functools.partial(cls, **defaults), metadata={"part": cls})


@dataclass(frozen=True)
class Key:
    """One leaf of a config: its flat name, where it sits, its type, default and help."""

    name: str
    path: tuple[str, ...]  # ("run", "seed"); an algorithm's own field: ("clip_range",)
    type: Any
    default: Any
    help: str

    @property
    def part(self) -> str:
        """The part holding it ("" for the algorithm's own fields)."""
        return self.path[0] if len(self.path) > 1 else ""


@functools.cache
def keys(cls: type) -> dict[str, Key]:
    """Every leaf of the config class ``cls`` by flat name, parts' leaves in their parts' order."""
    out: dict[str, Key] = {}

    def walk(owner: type, instance: Any, prefix: tuple[str, ...]) -> None:
        hints = typing.get_type_hints(owner)
        for f in dataclasses.fields(owner):
            default = getattr(instance, f.name)
            if "part" in f.metadata:
                walk(f.metadata["part"], default, (*prefix, f.name))
                continue
            if f.name in out:
                raise TypeError(f"{cls.__name__}: two fields are named {f.name} ({out[f.name].path})")
            out[f.name] = Key(f.name, (*prefix, f.name), hints[f.name], default, f.metadata.get("help", ""))

    walk(cls, cls(), ())
    parts = {k.part for k in out.values()}
    if parts & set(out):
        raise TypeError(f"{cls.__name__}: a field has the name of a part ({sorted(parts & set(out))})")
    return out


def part_classes(cls: type) -> dict[str, type]:
    """The parts of the config class ``cls`` by field name, in field order."""
    return {f.name: f.metadata["part"] for f in dataclasses.fields(cls) if "part" in f.metadata}


def lookup(cls: type, name: str, source: str) -> Key:
    """The leaf ``name`` (flat, or dotted as ``net.memory``) of ``cls``; UsageError naming the fix."""
    table = keys(cls)
    flat = name.rpartition(".")[2]
    found = table.get(flat)
    if found is not None and (flat == name or ".".join(found.path) == name):
        return found
    known = [*table, *(".".join(k.path) for k in table.values() if k.part)]
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    if found is not None:
        hint = f" (it is {'.'.join(found.path)})"
    raise UsageError(
        f"unknown hyperparameter '{name}' in {source}{hint}; `advantage train ALGO --help` lists them"
    )


def apply(config: C, overrides: dict[str, Any], source: str) -> C:
    """A copy of ``config`` with ``overrides`` (flat or dotted names, or a part's name holding a
    mapping of its leaves, as config.json nests them) checked and applied; each part changed is
    rebuilt once, so its checks see all its new values together. ``source`` names the overrides
    in errors."""
    tree: dict[str, Any] = {}
    for name, new in _dotted(type(config), overrides).items():
        key = lookup(type(config), name, source)
        node = tree
        for step in key.path[:-1]:
            node = node.setdefault(step, {})
        node[key.path[-1]] = coerce(key.name, key.type, new)
    return _replace(config, tree)


def _dotted(cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` with each part given as a mapping (``net: {memory: lstm}``) spelled out by
    dotted names (``net.memory``)."""
    parts = part_classes(cls)
    out: dict[str, Any] = {}
    for name, new in overrides.items():
        if name in parts and isinstance(new, dict):
            out |= {f"{name}.{k}": v for k, v in _dotted(parts[name], new).items()}
        else:
            out[name] = new
    return out


def _replace(obj: Any, tree: dict[str, Any]) -> Any:
    changes = {
        name: _replace(getattr(obj, name), new) if isinstance(new, dict) and _is_part(obj, name) else new
        for name, new in tree.items()
    }
    return dataclasses.replace(obj, **changes)


def _is_part(obj: Any, name: str) -> bool:
    return name in part_classes(type(obj))


def configure(config: type[C] | C, **overrides: Any) -> C:
    """``config`` (a config class, for its defaults, or a config) with ``overrides`` by flat
    name: ``configure(PPOConfig, env="Pendulum-v1", seed=1)``."""
    base = config() if isinstance(config, type) else config
    return apply(base, overrides, f"configure({type(base).__name__})")


def to_json(config: object) -> dict[str, Any]:
    """``config`` as JSON-ready nested dicts, marked with this format."""
    return {"config_format": FORMAT, **dataclasses.asdict(config)}


def flat(cls: type, saved: dict[str, Any]) -> dict[str, Any]:
    """A config of ``cls`` saved in either format as {flat name: value}; names ``cls`` does not
    know are kept, for the caller to refuse."""
    if "config_format" not in saved:
        return dict(saved)
    out: dict[str, Any] = {}

    def walk(owner: type, node: dict[str, Any]) -> None:
        parts = part_classes(owner)
        for name, v in node.items():
            if name in parts and isinstance(v, dict):
                walk(parts[name], v)
            elif name != "config_format":
                out[name] = v

    walk(cls, saved)
    return out


def from_json(cls: type, saved: dict[str, Any]) -> Any:
    """Rebuild a config of ``cls`` saved as JSON (which turned tuples into lists), checking every
    value. A flat config of the format before parts reads through the flat names; a key it had
    that ``cls`` no longer has is accepted where it holds the value it had to hold
    (``cls.FORMER_KEYS``), and refused otherwise."""
    saved = dict(saved)
    version = saved.pop("config_format", 1)
    if not isinstance(version, int) or not 1 <= version <= FORMAT:
        raise UsageError(
            f"saved config has config_format {version!r}; this version reads 1 to {FORMAT}: "
            "upgrade advantage to read it"
        )
    if version > 1:
        saved = flat(cls, saved | {"config_format": version})
    former = getattr(cls, "FORMER_KEYS", {})
    table = keys(cls)
    unknown = sorted(k for k in saved if k not in table and not (k in former and saved[k] == former[k]))
    if unknown:
        raise UsageError(f"saved config has fields this version does not know: {', '.join(unknown)}")
    return apply(cls(), {k: v for k, v in saved.items() if k in table}, "the saved config")


def require_positive(obj: Any, *names: str) -> None:
    """UsageError naming the first of ``names`` (fields of ``obj``) that is not > 0."""
    for name in names:
        if getattr(obj, name) <= 0:
            raise UsageError(f"{name} must be positive, got {getattr(obj, name)}")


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
