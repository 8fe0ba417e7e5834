"""A corpus of damaged and hostile checkpoints, made from real ones, through eval, resume and load.

Every file must be refused with one line (exit status 2, a UsageError in Python) or, where an
edit leaves a checkpoint that is still valid (e.g. a config field deleted: its default applies),
loaded and run without a traceback. None may import a module, unpickle, or leave a marker file.
"""

from __future__ import annotations

import copy
import io
import json
import pickle
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import save as save_tensors

from advantage.api import Model
from advantage.cli import main
from advantage.errors import UsageError
from advantage.run import checkpoint as ck

RUNS = {  # small real runs: one per checkpoint family (on-policy, replay with buffer, continuous, tabular)
    "ppo": "ppo CartPole-v1 --total-steps 256 --set num_envs=2 --set num_steps=64 --set batch_size=64 "
    "--set norm_obs=true --set hidden_sizes=[8,8]",
    "dqn": "dqn CartPole-v1 --total-steps 300 --save-replay --set buffer_size=500 --set learning_starts=100 "
    "--set log_every=100 --set hidden_sizes=[8,8] --set batch_size=16",
    "sac": "sac Pendulum-v1 --total-steps 240 --save-replay --set buffer_size=500 --set learning_starts=100 "
    "--set log_every=120 --set hidden_sizes=[8,8] --set batch_size=16",
    "q-learning": "q-learning FrozenLake-v1 --total-steps 2000 --set log_every=500",
}
MARKER_MODULE = "advantage_marker_env"
EVAL_READS = ("agent.", "actor.", "obs_norm.", "q")  # what evaluation loads; it needs no other tensor
ALL, BUT_EVAL = "refused by all", "refused by resume and load"  # what a variant must meet


class _Marker:
    """Unpickling this creates the marker file: the payload of the pickle and torch.save cases."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """(runs: algo → run folder, files: [(name, algo, bytes, must_refuse)], marker dir)."""
    root = tmp_path_factory.mktemp("corpus")
    markers = root / "markers"
    markers.mkdir()
    (root / "mod").mkdir()
    (root / "mod" / f"{MARKER_MODULE}.py").write_text(
        f"open({str(markers / 'imported')!r}, 'w').close()\nimport gymnasium\n\n"
        "class Env(gymnasium.Env):\n    pass\n"
    )
    runs = {}
    for algo, args in RUNS.items():
        folder = root / algo
        assert (
            main(["train", *args.split(), "--quiet", "--set", "eval_episodes=0", "--run-dir", str(folder)])
            == 0
        )
        runs[algo] = folder
    return runs, markers, root / "mod"


def _latest(folder: Path) -> bytes:
    return (folder / "checkpoints" / "latest.safetensors").read_bytes()


def _resave(tensors: dict[str, torch.Tensor], meta_json: str, extra: dict[str, str] | None = None) -> bytes:
    """A checkpoint with a digest recomputed over the edited contents: what a forger would write."""
    header = {"advantage": meta_json, "sha256": ck._digest(tensors, meta_json)} | (extra or {})
    return save_tensors({k: v.contiguous() for k, v in tensors.items()}, metadata=header)


def _paths(value, prefix=()):
    """Every path into a JSON document (dict keys; a list's first item), depth first."""
    yield prefix
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list) and value:
        yield from _paths(value[0], (*prefix, 0))


def _edit(meta, path, new=None, delete=False):
    out = copy.deepcopy(meta)
    target = out
    for key in path[:-1]:
        target = target[key]
    if delete:
        del target[path[-1]]
    else:
        target[path[-1]] = new
    return out


def _contents(data: bytes) -> tuple[dict[str, torch.Tensor], str, dict]:
    from safetensors.torch import load as load_tensors

    n = int.from_bytes(data[:8], "little")
    meta_json = json.loads(data[8 : 8 + n])["__metadata__"]["advantage"]
    return load_tensors(data), meta_json, json.loads(meta_json)


def grid_variants(data: bytes, full: bool = True):
    """Every metadata field of one checkpoint set to a wrong value (or deleted), re-digested; with
    ``full`` off, each field gets one of the wrong values in turn (a sixth of the files). Some
    edits leave a valid checkpoint (a deleted config field takes its default): no verdict here."""
    tensors, _, meta = _contents(data)
    wrong = (
        ("null", None), ("a string", "x"), ("-1", -1), ("2^70", 2**70), ("NaN", float("nan")),
        ("deleted", ...),
    )  # fmt: skip
    for i, path in enumerate(p for p in _paths(meta) if p):
        where = ".".join(map(str, path))
        for label, value in wrong if full else wrong[i % len(wrong) : i % len(wrong) + 1]:
            if value is ...:
                if isinstance(path[-1], str):
                    yield (
                        f"{where} deleted",
                        _resave(tensors, json.dumps(_edit(meta, path, delete=True))),
                        None,
                    )
            else:
                yield f"{where} = {label}", _resave(tensors, json.dumps(_edit(meta, path, value))), None


def variants(data: bytes, markers: Path):
    """(name, bytes, which load paths must refuse it) for the damaged and hostile versions of one
    checkpoint; evaluation loads only the policy, so a tensor it does not read may be missing."""
    n = int.from_bytes(data[:8], "little")
    # --- damage: truncations, bit flips, header lengths
    for cut in (0, 4, 8, 9, 8 + n // 2, 8 + n, len(data) // 2, len(data) - 1):
        yield f"truncated at {cut}", data[:cut], ALL
    for offset in (0, 3, 7, 8, 20, 8 + n // 3, 8 + n - 2, 8 + n + 1, len(data) - 5):
        flipped = bytearray(data)
        flipped[offset] ^= 0x40
        yield f"bit flip at {offset}", bytes(flipped), ALL
    for claimed in (2**63, 2**40, ck.HEADER_LIMIT + 1, len(data)):
        yield f"header length {claimed}", claimed.to_bytes(8, "little") + data[8:], ALL
    yield "empty file", b"", ALL
    yield "random bytes", bytes(range(256)) * 8, ALL
    # --- foreign payloads: a pickle and a torch.save that would create a marker if unpickled
    yield "pickle payload", pickle.dumps(_Marker(markers / "pickle")), ALL
    buffer = io.BytesIO()
    torch.save({"agent": _Marker(markers / "torch")}, buffer)
    yield "torch.save payload", buffer.getvalue(), ALL

    tensors, meta_json, meta = _contents(data)
    # --- metadata the digest does not cover; metadata that is not an object or too deep
    yield "metadata key outside the digest", _resave(tensors, meta_json, {"extra": "x" * 1000}), ALL
    yield "meta is a list", _resave(tensors, "[1, 2, 3]"), ALL
    yield "meta is a number", _resave(tensors, "7"), ALL
    yield "meta nested 100,000 deep", _resave(tensors, "[" * 100_000 + "]" * 100_000), ALL
    # --- the named edits of the issue, each re-digested
    named = {
        "missing algo": _edit(meta, ("algo",), delete=True),
        "unknown algo": _edit(meta, ("algo",), "mystery"),
        "missing env_state": _edit(meta, ("env_state",), delete=True),
        "string step": _edit(meta, ("step",), "100"),
        "negative step": _edit(meta, ("step",), -5),
        "env antigravity": _edit(meta, ("config", "env"), "antigravity:X"),
        "env venv.__main__": _edit(meta, ("config", "env"), "venv.__main__:X"),
        "env marker module": _edit(meta, ("config", "env"), f"{MARKER_MODULE}:Env"),
        "env marker module id": _edit(meta, ("config", "env"), f"{MARKER_MODULE}:Thing-v0"),
        "hidden_sizes 16000x16000": _edit(meta, ("config", "hidden_sizes"), [16000, 16000]),
        "memory lstm of 60000": _edit(
            _edit(meta, ("config", "memory"), "lstm"), ("config", "memory_size"), 60_000
        ),
        "num_envs 1e9": _edit(meta, ("config", "num_envs"), 10**9),
        "config is a list": _edit(meta, ("config",), [1]),
        "wrong format": _edit(meta, ("format",), "other"),
    }
    if "rng" in meta and isinstance(meta["rng"], dict) and "python" in meta["rng"]:
        named["short python RNG state"] = _edit(meta, ("rng", "python", 1), meta["rng"]["python"][1][:10])
        named["numpy RNG state out of range"] = _edit(meta, ("rng", "numpy", 1, 0), 2**40)
    for name, edited in named.items():
        yield name, _resave(tensors, json.dumps(edited)), ALL
    # --- every tensor: another dtype, another shape, NaN, removed; one tensor more
    for name, t in tensors.items():
        others = {k: v for k, v in tensors.items() if k != name}
        read = ALL if name.startswith(EVAL_READS) else BUT_EVAL
        cast = torch.int32 if t.dtype != torch.int32 else torch.float32
        yield f"{name} as {cast}", _resave(others | {name: t.to(cast)}, meta_json), read
        reshaped = torch.zeros(*t.shape, 2, dtype=t.dtype)
        yield f"{name} reshaped", _resave(others | {name: reshaped}, meta_json), read
        yield f"{name} removed", _resave(others, meta_json), read
        if t.is_floating_point() and t.numel():  # every float tensor is checked before anything is built
            nan = torch.full_like(t, float("nan"))
            yield f"{name} all NaN", _resave(others | {name: nan}, meta_json), ALL
    yield "a tensor more", _resave(tensors | {"stowaway": torch.zeros(3)}, meta_json), BUT_EVAL


def _one_line_refusal(code: int, err: str) -> bool:
    return code == 2 and err.count("\n") == 1 and err.startswith("advantage: error: ")


def run_corpus(corpus, files, tmp_path, capsys, monkeypatch) -> dict[str, int]:
    """Each file through eval, resume and load; returns the tally; fails on any traceback,
    multi-line error, marker, or a must-refuse file that some path accepted."""
    runs, markers, module_dir = corpus
    monkeypatch.syspath_prepend(str(module_dir))
    monkeypatch.chdir(tmp_path)
    failures, tally = [], {"files": len(files), "refused": 0, "accepted": 0}
    for k, (name, algo, blob, must_refuse) in enumerate(files):
        case = f"{algo}: {name}"
        path = tmp_path / f"{k}.safetensors"
        path.write_bytes(blob)
        folder = tmp_path / f"run{k}"
        shutil.copytree(runs[algo], folder)
        (folder / "checkpoints" / "latest.safetensors").write_bytes(blob)
        total = RUNS[algo].split()[RUNS[algo].split().index("--total-steps") + 1]  # no training past it
        resume = ["train", "--resume", str(folder), "--quiet", "--total-steps", total]
        outcomes = []
        for argv in (["eval", str(path), "--episodes", "1"], resume):
            try:
                code = main(argv)
            except Exception as exc:  # a traceback: what this test exists to find
                capsys.readouterr()
                failures.append(f"{case}: `{argv[0]}` raised {type(exc).__name__}: {exc}"[:300])
                continue
            err = capsys.readouterr().err
            if code == 0:
                outcomes.append("accepted")
            elif _one_line_refusal(code, err):
                outcomes.append("refused")
            else:
                failures.append(f"{case}: `{argv[0]}` exit {code}: {err[-300:]}")
        try:
            Model.load(path)
            outcomes.append("accepted")
        except UsageError as exc:
            outcomes.append("refused" if "\n" not in str(exc) else "multi-line")
        except Exception as exc:
            failures.append(f"{case}: load raised {type(exc).__name__}: {exc}"[:300])
        allowed = {ALL: [["refused"] * 3], BUT_EVAL: [["refused"] * 3, ["accepted", "refused", "refused"]]}
        if must_refuse and outcomes not in allowed[must_refuse]:
            failures.append(f"{case}: must be refused, got {outcomes}")
        for outcome in outcomes:
            tally[outcome] = tally.get(outcome, 0) + 1
        shutil.rmtree(folder)
        path.unlink()
    assert not failures, "\n".join(failures[:20])
    assert list(markers.iterdir()) == [], "a checkpoint made advantage import or unpickle code"
    import sys

    assert MARKER_MODULE not in sys.modules
    return tally


def test_damaged_and_hostile_checkpoints_are_refused_in_one_line(corpus, tmp_path, capsys, monkeypatch):
    runs, markers, _ = corpus
    files = [(n, a, b, r) for a, f in runs.items() for n, b, r in variants(_latest(f), markers)]
    tally = run_corpus(corpus, files, tmp_path, capsys, monkeypatch)
    print(f"\n{tally}")


def test_every_metadata_field_edited_is_refused_or_loads(corpus, tmp_path, capsys, monkeypatch):
    runs, _, _ = corpus
    files = [(n, a, b, r) for a, f in runs.items() for n, b, r in grid_variants(_latest(f), full=False)]
    tally = run_corpus(corpus, files, tmp_path, capsys, monkeypatch)
    print(f"\n{tally}")


@pytest.mark.slow
def test_every_metadata_field_with_every_wrong_value(corpus, tmp_path, capsys, monkeypatch):
    runs, _, _ = corpus
    files = [(n, a, b, r) for a, f in runs.items() for n, b, r in grid_variants(_latest(f))]
    tally = run_corpus(corpus, files, tmp_path, capsys, monkeypatch)
    print(f"\n{tally}")
