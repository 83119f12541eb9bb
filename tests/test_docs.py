"""The README and the documentation site say what is true of the repository.

The site builds strictly (no broken link, missing page or unparsable docstring), every relative
link of the README and the pages points at a file (and heading) that exists, every
``python -m torchrl_sketch...`` module they name can be run, and every command of the getting-started
page and of the README's code blocks is one that CI (``.ci/run``) runs.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
DOCS = REPO_ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
README = REPO_ROOT / "README.md"

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
MODULE = re.compile(r"python -m (torchrl_sketch(?:\.\w+)*)")
SCRIPT = re.compile(r"python ((?:[\w.-]+/)*[\w.-]+\.py)")
CODE_BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
HEADING = re.compile(r"^#{1,6} (.+?)\s*$", re.MULTILINE)


def without_code(text: str) -> str:
    """The Markdown outside fenced code blocks and inline code spans (where links are links)."""
    return re.sub(r"`[^`\n]*`", "", CODE_BLOCK.sub("", text))


def anchors(page: Path) -> set[str]:
    """Heading ids as MkDocs' toc extension writes them (GitHub's agree for these headings)."""
    ids = set()
    for heading in HEADING.findall(CODE_BLOCK.sub("", page.read_text())):
        text = re.sub(r"[^\w\s-]", "", heading.replace("`", "")).strip().lower()
        ids.add(re.sub(r"[-\s]+", "-", text))
    return ids


def bash_commands(page: Path) -> list[str]:
    """The command lines of a page's ``bash`` code blocks, comments and continuations joined."""
    commands = []
    for language, body in CODE_BLOCK.findall(page.read_text()):
        if language != "bash":
            continue
        for line in body.replace("\\\n", " ").splitlines():
            command = re.sub(r"\s+#.*$", "", line).strip()
            if command and not command.startswith("#"):
                commands.append(re.sub(r"\s+", " ", command))
    return commands


def ci_script() -> str:
    """``.ci/run`` with its ``NAME=value`` assignments substituted into the lines after them."""
    values: dict[str, str] = {}
    lines = []
    for line in (REPO_ROOT / ".ci" / "run").read_text().splitlines():
        for name, value in values.items():
            line = line.replace("${" + name + "}", value).replace("$" + name, value)
        assignment = re.fullmatch(r"([A-Z_]+)=(\S+)", line.strip())
        if assignment:
            values[assignment[1]] = assignment[2]
        lines.append(re.sub(r"\s+", " ", line))
    return "\n".join(lines)


@pytest.mark.parametrize("page", [README, *PAGES], ids=lambda page: str(page.relative_to(REPO_ROOT)))
def test_relative_links_point_at_existing_files_and_headings(page):
    broken = []
    for target in LINK.findall(without_code(page.read_text())):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve()
        if not file.exists():
            broken.append(f"{target}: no file {file}")
        elif (anchor and file.suffix == ".md" and "api" not in file.relative_to(REPO_ROOT).parts
              and anchor not in anchors(file)):
            broken.append(f"{target}: no heading #{anchor} in {file.name}")
    assert not broken, f"{page.name}: " + "; ".join(broken)


def test_readme_links_into_the_site():
    """The landing page is short and leads into the pages (its links work on GitHub as well)."""
    text = README.read_text()
    assert len(text.encode()) <= 12 * 1024, f"README.md is {len(text.encode())} bytes; keep it at most 12 KiB"
    linked = {(REPO_ROOT / target.partition("#")[0]).resolve() for target in LINK.findall(text)}
    assert DOCS / "getting-started.md" in linked and DOCS / "index.md" in linked


def test_every_named_module_and_script_exists():
    missing = []
    for page in [README, *PAGES]:
        text = page.read_text()
        for module in set(MODULE.findall(text)):
            path = REPO_ROOT / Path(*module.split("."))
            if not (path.with_suffix(".py").is_file() or (path / "__main__.py").is_file()):
                missing.append(f"{page.name}: python -m {module}")
        for script in set(SCRIPT.findall(text)):
            if not (REPO_ROOT / script).is_file():
                missing.append(f"{page.name}: python {script}")
    assert not missing, missing


@pytest.mark.parametrize("page", [DOCS / "getting-started.md", README], ids=lambda page: page.name)
def test_first_commands_are_run_by_ci(page):
    """What a newcomer runs first is what CI runs, so a fresh clone is known to do what the page says."""
    commands = bash_commands(page)
    assert {"make demo", "make test"} <= set(commands), commands
    script = ci_script()
    not_in_ci = [c for c in commands if not re.search(r"(^|[\s;({])" + re.escape(c) + r"($|[\s;)])", script, re.MULTILINE)]
    assert not not_in_ci, f"{page.name} shows commands that .ci/run does not run: {not_in_ci}"


def test_site_builds_strictly(tmp_path):
    missing = [name for name in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers")
               if importlib.util.find_spec(name) is None]
    if missing:
        pytest.skip(f"the documentation tools are not installed ({', '.join(missing)}): pip install -e '.[docs]'")
    site = tmp_path / "site"
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=REPO_ROOT, capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    for page in PAGES:
        built = site / page.relative_to(DOCS).with_suffix("") / "index.html"
        if page.name == "index.md":
            built = site / page.relative_to(DOCS).parent / "index.html"
        assert built.is_file(), f"{page} was not built"
    # The API reference is rendered from the docstrings, not left as `::: module` directives, and the
    # docstrings' Sphinx roles became links (docs/hooks/sphinx_roles.py) rather than ":func:" text.
    envs = (site / "api" / "envs" / "index.html").read_text()
    assert 'id="torchrl_sketch.envs.sketch_env.SketchEnv"' in envs and ":::" not in envs
    assert 'href="../canvas/#torchrl_sketch.canvas.pack_canvas"' in envs
    api = " ".join(page.read_text() for page in (site / "api").rglob("*.html"))
    assert not re.findall(r":(?:func|meth|attr|class|mod|data):<code>", api)
