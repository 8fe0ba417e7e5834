"""The import graph of src/advantage, read from the AST, against the layers that the docs' layout
page (docs/concepts/layout.md) lists: no module imports a package of a higher layer or another
package of its own layer, no two modules import each other round a cycle, and an import inside a
function is a third-party module that start-up time or an optional extra keeps out of the top,
with a comment saying so."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "src" / "advantage"


def layers() -> dict[str, int]:
    """Package (or top-level module) → its layer, from the layout page's "Layers, bottom to top" list."""
    text = (ROOT / "docs" / "concepts" / "layout.md").read_text()
    listed = re.findall(r"^(\d+)\. ((?:`[\w.]+/?` ?)+)", text, re.M)
    assert listed, "docs/concepts/layout.md lists the layers as '1. `errors`', '2. `core/`', ..."
    return {name.strip("/"): int(n) for n, names in listed for name in re.findall(r"`([\w.]+/?)`", names)}


def modules() -> dict[str, Path]:
    found = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def package(module: str) -> str:
    """``advantage.core.tree`` → ``core``; ``advantage.errors`` → ``errors.py``'s name ``errors``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports(path: Path, module: str) -> list[tuple[str, ast.stmt, bool]]:
    """(imported module, the statement, whether it sits inside a function) of every import."""
    tree = ast.parse(path.read_text())
    inside = {
        id(n)
        for f in ast.walk(tree)
        if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef)
        for n in ast.walk(f)
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node, id(node) in inside) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
                base = ".".join(here[: len(here) - node.level + 1] + ([base] if base else []))
            names = [f"{base}.{a.name}" for a in node.names]  # a module's name, or a thing's in base
            found += [(name, node, id(node) in inside) for name in names]
    return found


def graph() -> dict[str, set[str]]:
    known = modules()
    edges: dict[str, set[str]] = {m: set() for m in known}
    for module, path in known.items():
        for name, _, _ in imports(path, module):
            while name and name not in known and "." in name:
                name = name.rsplit(".", 1)[0]
            if name in known and name != module and name != "advantage":
                edges[module].add(name)
    return edges


def test_the_layout_section_names_every_package():
    listed = layers()
    packages = {package(m) for m in modules()} - {""}
    assert packages <= set(listed), f"not in the layout page's layers: {sorted(packages - set(listed))}"


def test_no_module_imports_upward_or_sideways():
    listed = layers()
    wrong = []
    for module, targets in graph().items():
        mine = package(module)
        if not mine:  # advantage/__init__.py: the package's face, on top
            continue
        for target in targets:
            theirs = package(target)
            if theirs != mine and listed[theirs] >= listed[mine]:
                wrong.append(f"{module} imports {target} (layer {listed[mine]} → {listed[theirs]})")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle():
    edges = graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                cycles.append(" → ".join(stack[stack.index(t) :] + [t]))
            elif t not in state:
                visit(t, stack + [t])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def test_imports_inside_functions_are_third_party_and_say_why():
    wrong = []
    for module, path in modules().items():
        lines = path.read_text().splitlines()
        for name, node, inside in imports(path, module):
            if not inside or package(module) == "cli":  # the command line imports what a command runs
                continue
            comment = "#" in lines[node.lineno - 1] or lines[node.lineno - 2].strip().startswith("#")
            if name.split(".")[0] == "advantage":
                wrong.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {name} inside a function")
            elif not comment:
                wrong.append(
                    f"{path.relative_to(ROOT)}:{node.lineno} imports {name} inside a function, uncommented"
                )
    assert not wrong, "\n".join(wrong)


def test_the_checks_see_a_wrong_import(tmp_path, monkeypatch):
    """The graph is read from the files: an upward import written into a copy is found."""
    core = SRC / "core" / "tree.py"
    bad = core.read_text() + "\nfrom advantage.algos import ppo  # noqa\n"
    monkeypatch.setattr(
        Path, "read_text", lambda self, *a, **k: bad if self == core else Path.read_bytes(self).decode()
    )
    edges = graph()
    assert "advantage.algos.ppo" in edges["advantage.core.tree"]
    listed = layers()
    assert listed[package("advantage.algos.ppo")] > listed[package("advantage.core.tree")]
