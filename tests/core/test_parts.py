"""Configs made of parts: one table of flat names per algorithm, dotted names for the same
values, the saved form of each format, and each part checked by its owner."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import pytest

from advantage import algos
from advantage.algos import dqn, ppo, q_learning, sac
from advantage.core.parts import FORMAT, apply, configure, flat, from_json, keys, lookup, to_json
from advantage.errors import UsageError
from advantage.nets.part import NetPart

SRC = Path(__file__).resolve().parents[2] / "src" / "advantage"


@pytest.mark.parametrize("algo", sorted(algos.ALGOS))
def test_every_leaf_of_every_config_has_one_flat_name_and_survives_json(algo):
    cls = algos.get(algo).Config
    table = keys(cls)  # raises on two leaves of one name, or a leaf named like a part
    assert {"seed", "total_steps", "env", "env_kwargs"} <= set(table)
    assert table["seed"].path == ("run", "seed") and table["env"].path == ("task", "env")
    cfg = cls()
    saved = json.loads(json.dumps(to_json(cfg)))  # tuples become lists, as on disk
    assert saved["config_format"] == FORMAT and from_json(cls, saved) == cfg
    assert set(flat(cls, saved)) == set(table)


def test_a_flat_name_and_its_dotted_form_set_the_same_value():
    flat_set = apply(ppo.PPOConfig(), {"memory": "lstm", "seed": 3}, "--set")
    dotted = apply(ppo.PPOConfig(), {"net.memory": "lstm", "run.seed": 3}, "--set")
    assert flat_set == dotted and dotted.net.memory == "lstm" and dotted.run.seed == 3
    assert dotted.net.hidden_sizes == (64, 64)  # the rest of the part as it was
    with pytest.raises(UsageError, match=r"unknown hyperparameter 'run\.memory'.*\(it is net\.memory\)"):
        apply(ppo.PPOConfig(), {"run.memory": "lstm"}, "--set")
    with pytest.raises(UsageError, match="did you mean clip_range"):
        lookup(ppo.PPOConfig, "clip_rang", "--set")
    nested = apply(
        ppo.PPOConfig(), {"net": {"memory": "lstm"}, "run": {"seed": 3}}, "my.yaml"
    )  # as config.json
    assert nested == dotted
    with pytest.raises(
        UsageError, match=r"unknown hyperparameter 'net\.seed' in my\.yaml \(it is run\.seed\)"
    ):
        apply(ppo.PPOConfig(), {"net": {"seed": 3}}, "my.yaml")
    assert apply(ppo.PPOConfig(), {"env_kwargs": {"g": 9.8}}, "--set").task.env_kwargs == {"g": 9.8}  # a leaf


def test_each_part_checks_its_own_fields_with_all_its_new_values_at_once():
    with pytest.raises(UsageError, match="frame_skip must be at least 1"):
        configure(ppo.PPOConfig, frame_skip=0)
    with pytest.raises(UsageError, match="memory_heads .* must divide memory_size"):
        configure(ppo.PPOConfig, memory="transformer", memory_size=30)
    # the transformer's fields are checked together with memory=transformer, not one at a time
    cfg = configure(ppo.PPOConfig, memory="transformer", memory_heads=2, memory_context=8)
    assert (cfg.net.memory, cfg.net.memory_heads, cfg.net.memory_context) == ("transformer", 2, 8)
    with pytest.raises(UsageError, match="keep no memory"):
        configure(sac.SACConfig, memory="lstm")
    with pytest.raises(UsageError, match="leave share_encoder at true"):
        configure(dqn.DQNConfig, share_encoder=False)


def test_each_algorithm_keeps_its_own_defaults_for_a_shared_part():
    assert ppo.PPOConfig().net == NetPart()
    assert sac.SACConfig().net.hidden_sizes == (256, 256) and sac.SACConfig().net.activation == "relu"
    assert dqn.DQNConfig().net.hidden_sizes == (64, 64) and not dqn.DQNConfig().net.ortho_init
    assert algos.get("npg").Config().net.share_encoder is False
    assert (
        sac.SACConfig().task.env == "Pendulum-v1" and q_learning.QLearningConfig().task.env == "FrozenLake-v1"
    )


def test_a_flat_config_of_the_format_before_parts_reads_through_the_same_names():
    old = {k.name: k.default for k in keys(ppo.PPOConfig).values()}
    old |= {"hidden_sizes": [32], "frame_skip": 2, "seed": 7, "intrinsic": "rnd"}
    cfg = from_json(ppo.PPOConfig, old)
    assert (cfg.net.hidden_sizes, cfg.atari.frame_skip, cfg.run.seed, cfg.curiosity.intrinsic) == (
        (32,),
        2,
        7,
        "rnd",
    )
    # tabular Q-learning has no Atari part; its old configs carried the fields at their defaults
    tabular = {k.name: k.default for k in keys(q_learning.QLearningConfig).values()}
    assert from_json(q_learning.QLearningConfig, tabular | {"frame_skip": 4, "max_pool": True}).atari is None
    with pytest.raises(UsageError, match="fields this version does not know: frame_skip"):
        from_json(q_learning.QLearningConfig, tabular | {"frame_skip": 2})
    with pytest.raises(UsageError, match="does not know: hidden_width"):
        from_json(ppo.PPOConfig, {"hidden_width": 3})


def test_a_config_of_a_newer_format_is_refused_with_the_fix():
    saved = to_json(ppo.PPOConfig()) | {"config_format": FORMAT + 1}
    with pytest.raises(UsageError, match="upgrade advantage"):
        from_json(ppo.PPOConfig, saved)


def test_no_function_reads_a_config_typed_any():
    """Every function that takes a config names its type: a part, a family's config, or the
    ``Config`` protocol of what every config has; none reads an untyped ``cfg`` by getattr."""
    found = []
    for path in SRC.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                for arg in node.args.args + node.args.kwonlyargs:
                    if arg.arg in ("cfg", "config") and isinstance(arg.annotation, ast.Name):
                        if arg.annotation.id == "Any":
                            found.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}")
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) in ("getattr", "hasattr"):
                if node.args and getattr(node.args[0], "id", None) == "cfg":
                    found.append(f"{path.relative_to(SRC)}:{node.lineno} getattr(cfg, ...)")
    assert not found


def test_help_text_of_every_leaf_is_written_where_its_part_is():
    for algo in algos.ALGOS:
        for key in keys(algos.get(algo).Config).values():
            assert key.help, f"{algo}: {'.'.join(key.path)} has no help"
    assert dataclasses.is_dataclass(NetPart) and "encoder" in NetPart.__doc__
