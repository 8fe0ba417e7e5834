"""The documentation site (``docs/``, ``mkdocs.yml``): every code block runs, the site builds
strictly, and a real browser finds what a reader looks for.

Each page's blocks run in order in one temporary folder, as a reader would type them:

- ``bash`` blocks as one ``bash -euo pipefail`` script, ``python`` blocks as one script each;
- a ``console`` block's ``$ `` lines as commands, each followed by the output it must print;
- a block with a ``title="FILE"`` is written to FILE first (a config file the next block reads);
- a ``text`` block marked ``<!-- test: output -->`` is the output the block before it must print
  (``...`` matches anything, across lines, as doctest's ELLIPSIS does); one marked
  ``<!-- test: set-up -->`` holds commands that ``.ci/run`` runs itself, and must say what the
  README's set-up commands say; one marked ``<!-- test: tree -->`` is a map of the source (a folder
  at the margin, its entries two spaces in), and every file and folder it names must exist.
  Any other unmarked block fails the test: mark it or make it run.

``<!-- test: slow ... -->`` anywhere on a page runs it only with ``-m slow`` (a page of several
presets). ``<!-- test: budget=N -->`` before a block sets its training budget (``--total-steps N``, a
Python ``learn(N)`` or ``total_steps=N``) so that the default test run stays short; the page shows
the budget a reader would use.
"""

from __future__ import annotations

import http.server
import os
import re
import shutil
import subprocess
import sys
import threading
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
FENCE = re.compile(r"^```(\w+)?([^\n]*)\n(.*?)^```\s*$", re.S | re.M)
DIRECTIVE = re.compile(r"<!-- test: ([^>]*?) -->\s*$")
TIMEOUT_S = 300


@dataclass
class Block:
    lang: str
    title: str | None
    code: str
    directive: str  # the <!-- test: ... --> right before it, or ""
    line: int


def blocks(page: Path) -> list[Block]:
    text = page.read_text()
    found = []
    for match in FENCE.finditer(text):
        before = text[: match.start()].rstrip("\n").splitlines()
        directive = DIRECTIVE.search(before[-1]) if before else None
        title = re.search(r'title="([^"]+)"', match.group(2))
        found.append(
            Block(
                lang=match.group(1) or "",
                title=title.group(1) if title else None,
                code=match.group(3),
                directive=directive.group(1) if directive else "",
                line=text[: match.start()].count("\n") + 1,
            )
        )
    return found


def budgeted(code: str, directive: str) -> str:
    """``code`` with its training budget replaced by the directive's ``budget=N``."""
    found = re.search(r"budget=(\d+)", directive)
    if not found:
        return code
    n = found.group(1)
    code = re.sub(r"--total-steps \d+", f"--total-steps {n}", code)
    code = re.sub(r"total_steps=[\d_]+", f"total_steps={n}", code)
    return re.sub(r"\.learn\([\d_]+", f".learn({n}", code)


def matches(expected: str, actual: str) -> bool:
    pattern = ".*".join(re.escape(part) for part in expected.strip().split("..."))
    return re.fullmatch(pattern, actual.strip(), re.S) is not None


def environment() -> dict[str, str]:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT / "tests" / "envs"))
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # `advantage`
    return env


def run(cmd: list[str], cwd: Path, where: str) -> str:
    """What ``cmd`` printed (stdout and stderr, as a terminal shows them); a failure fails the test."""
    done = subprocess.run(
        cmd, cwd=cwd, env=environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        timeout=TIMEOUT_S,
    )  # fmt: skip
    if done.returncode != 0:
        pytest.fail(f"{where} failed (exit {done.returncode}):\n{done.stdout}")
    return done.stdout


def run_page(page: Path, folder: Path) -> None:
    page_blocks = blocks(page)
    output = None  # what the block before printed
    for k, block in enumerate(page_blocks):
        where = f"{page.relative_to(ROOT) if page.is_relative_to(ROOT) else page}:{block.line}"
        if block.title is not None:
            (folder / block.title).write_text(block.code)
            continue
        code = budgeted(block.code, block.directive)
        if block.lang == "bash":
            output = run(["bash", "-euo", "pipefail", "-c", code], folder, where)
        elif block.lang == "python":
            script = folder / f"block_{k}.py"
            script.write_text(code)
            output = run([sys.executable, str(script)], folder, where)
        elif block.lang == "console":
            run_console(code, folder, where)
            output = None
        elif block.directive == "output":
            assert output is not None, f"{where}: an output block follows no block that ran"
            assert matches(code, output), f"{where}: printed\n{output}\nwhere the page shows\n{code}"
        elif block.directive == "set-up":
            readme = (ROOT / "README.md").read_text()
            for line in code.splitlines():
                command = line.split("#")[0].strip()
                for part in filter(None, (p.strip() for p in command.split("&&"))):
                    assert part in readme, f"{where}: '{part}' is not among the README's set-up commands"
        elif block.directive == "tree":
            missing = absent_from_tree(block.code, ROOT)
            assert not missing, f"{where}: the map names what is not there: {missing}"
        else:
            pytest.fail(f"{where}: a {block.lang or 'plain'} block that does not run; mark it or make it run")


def absent_from_tree(code: str, root: Path) -> list[str]:
    """The paths a map of the source names that do not exist under ``root``: a folder at the
    margin (``src/advantage/``), an entry two spaces in (a folder or a module), and the
    ``name.py`` files and ``name/`` folders its description mentions, inside that entry's folder."""
    missing, top, folder = [], root, root
    for line in code.splitlines():
        entry = re.match(r"^( {0,2})([\w.][\w./]*)(?=\s|$)", line)
        if entry:
            indent, name = entry.groups()
            path = (root if not indent else top) / name
            if not path.exists():
                missing.append(str(path.relative_to(root)))
            if not indent:
                top = folder = path
            else:
                folder = path if name.endswith("/") else top
        described = line[entry.end() if entry else 0 :]
        for mentioned in re.findall(r"(?<![\w./])(\w+\.py|\w+/)(?![\w.])", described):
            if not (folder / mentioned).exists():
                missing.append(str((folder / mentioned).relative_to(root)))
    return missing


def run_console(code: str, folder: Path, where: str) -> None:
    """``$ command`` lines, each followed by the output it must print (its exit code is free: a
    page may show a refusal)."""
    steps = re.split(r"^\$ ", code, flags=re.M)[1:]
    for step in steps:
        command, _, expected = step.partition("\n")
        done = subprocess.run(
            ["bash", "-c", command], cwd=folder, env=environment(), capture_output=True, text=True,
            timeout=TIMEOUT_S,
        )  # fmt: skip
        printed = done.stdout + done.stderr
        assert matches(expected, printed), (
            f"{where}: `{command}` printed\n{printed}\nwhere the page shows\n{expected}"
        )


PAGES = sorted(DOCS.rglob("*.md"))


def marked(page: Path) -> pytest.param:
    """A page whose text holds ``<!-- test: slow ... -->`` runs only with ``-m slow``."""
    slow = re.search(r"<!-- test: slow\b", page.read_text()) is not None
    return pytest.param(page, id=str(page.relative_to(DOCS)), marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("page", [marked(p) for p in PAGES])
def test_every_code_block_of_the_page_runs(page, tmp_path):
    run_page(page, tmp_path)


def test_the_harness_fails_a_block_that_breaks(tmp_path):
    """The checks above can fail: a wrong output, a failing command, an unmarked block."""
    page = tmp_path / "page.md"
    page.write_text("```bash\necho one\n```\n\n<!-- test: output -->\n```text\ntwo\n```\n")
    with pytest.raises(AssertionError, match="where the page shows"):
        run_page(page, tmp_path)
    page.write_text("```bash\nfalse\n```\n")
    with pytest.raises(pytest.fail.Exception, match="failed"):
        run_page(page, tmp_path)
    page.write_text("```text\nnot run\n```\n")
    with pytest.raises(pytest.fail.Exception, match="does not run"):
        run_page(page, tmp_path)
    page.write_text("```console\n$ echo hello\nhel...\n```\n")
    run_page(page, tmp_path)  # the ellipsis matches
    assert budgeted("advantage train ppo X --total-steps 100000", "budget=64").endswith("--total-steps 64")
    assert budgeted("m.learn(100_000, callbacks=[])", "budget=64") == "m.learn(64, callbacks=[])"
    tree = "src/advantage/\n  core/       returns.py (GAE), rollouts.py\n  api.py      the API\n  gone.py\n"
    assert absent_from_tree(tree, ROOT) == ["src/advantage/core/rollouts.py", "src/advantage/gone.py"]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site, built with ``mkdocs build --strict``: no broken link, no missing reference, no
    page outside the navigation."""
    pytest.importorskip("mkdocs", reason="the docs extra: pip install -e '.[docs]'")
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(out)],
        capture_output=True, text=True, env=dict(os.environ, NO_MKDOCS_2_WARNING="1"), timeout=TIMEOUT_S,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def test_the_site_builds_strictly_with_every_page_in_the_navigation(site):
    import yaml

    listed = set()

    def walk(nav) -> None:
        for item in nav:
            for value in item.values() if isinstance(item, dict) else [item]:
                walk(value) if isinstance(value, list) else listed.add(value)

    walk(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"])
    assert listed == {str(p.relative_to(DOCS)) for p in PAGES}
    assert (site / "index.html").is_file() and (site / "search" / "search_index.json").is_file()


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("no Chromium to open the site with: apt install chromium")


@pytest.fixture(scope="module")
def served(site):
    """The built site over HTTP on a free local port (the search index is fetched, which a
    browser refuses from file:// pages)."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), partial(Quiet, directory=str(site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


def test_a_browser_sees_the_landing_page_search_and_the_api(served, tmp_path):
    """Headless Chromium (Debian's), driven by Playwright: the landing page renders, the search
    finds PPO, the API page shows learn()'s signature, the benchmarks page its tables and a
    figure; screenshots in ``tmp_path``."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="the docs extra: pip install -e '.[docs]'")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium(), args=["--no-sandbox"])
        try:
            page = browser.new_page()
            page.goto(f"{served}/")
            assert page.locator("h1").first.inner_text().rstrip("¶") == "advantage"  # its permalink
            assert page.locator("table").first.is_visible()
            page.screenshot(path=tmp_path / "landing.png")
            page.goto(f"{served}/?q=PPO")  # the theme opens its search with the query
            page.wait_for_selector(".md-search-result__item", timeout=30_000)
            results = page.locator(".md-search-result__item").all_inner_texts()
            assert any("PPO" in r for r in results), results
            page.screenshot(path=tmp_path / "search.png")
            page.goto(f"{served}/reference/api/")
            signatures = page.locator(".doc-signature").all_inner_texts()
            assert any("def learn(" in s or "learn(" in s for s in signatures), signatures[:5]
            page.screenshot(path=tmp_path / "api.png", full_page=False)
            page.goto(f"{served}/benchmarks/")  # generated by `python -m benchmarks report`
            headers = page.locator("th").all_inner_texts()
            assert "IQM [95% CI]" in headers and "env_workers=2 / in-process" in headers, headers[:20]
            figure = page.locator("img[src*='figures/benchmarks']").first  # a suite's learning curves
            figure.scroll_into_view_if_needed()
            assert figure.evaluate("i => i.complete && i.naturalWidth > 0")
            figure.screenshot(path=tmp_path / "figure.png")
        finally:
            browser.close()
