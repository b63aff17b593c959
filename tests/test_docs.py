"""The documentation: the docs site builds in strict mode, and README.md stays a short front page.

``mkdocs build --strict`` (mkdocs.yml turns broken links, broken anchors and pages missing from
``nav`` into warnings, which strict mode makes errors) needs the ``docs`` extra and is skipped
without it; the README checks need nothing.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: The front page's length limit (lines).
MAX_README_LINES = 260
#: Markdown links and images, inline form: ``[text](target)`` / ``![alt](target "title")``.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _readme_lines() -> list[str]:
    return README.read_text(encoding="utf-8").splitlines()


def _setup_command(ending: str) -> str:
    """The README's one indented set-up command line that starts a fresh venv and ends so."""
    found = [line.strip() for line in _readme_lines()
             if line.startswith("    python3 -m venv .venv") and line.rstrip().endswith(ending)]
    assert len(found) == 1, (
        f"README.md: expected one indented set-up command ending {ending!r}, found {found}")
    return found[0]


def _github_slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("material")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert result.returncode == 0, (
        f"mkdocs build --strict failed:\n{result.stderr}\n{result.stdout}")
    assert (tmp_path / "site" / "index.html").is_file()


def test_readme_is_a_front_page():
    lines = _readme_lines()
    assert len(lines) <= MAX_README_LINES, (
        f"README.md has {len(lines)} lines; the front page keeps at most {MAX_README_LINES} "
        "(move details to a page under docs/)")


def test_readme_setup_commands_and_ci():
    main = _setup_command("python train.py --algo sac")
    test = _setup_command("python -m pytest -q -n auto")
    for command in (main, test):
        assert " && . .venv/bin/activate && pip install -c constraints.txt -e " in command, command
    # .ci/run is what CI runs: the README's test command, step by step.
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    pytest_step = test.rsplit("&&", 1)[1].strip()
    assert pytest_step in [line.strip() for line in ci], (
        f".ci/run does not run the README's test command {pytest_step!r}")
    extras = re.search(r'-e (".*?"|\S+)', test).group(1)
    assert any("-c constraints.txt" in line and f"-e {extras}" in line for line in ci), (
        f".ci/run does not install the README's test extras {extras}")


def test_readme_links_resolve():
    text = README.read_text(encoding="utf-8")
    # Links inside code (fenced blocks, indented blocks, code spans) are not links.
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = "\n".join(line for line in text.splitlines() if not line.startswith("    "))
    text = re.sub(r"`[^`\n]*`", "``", text)
    anchors = {_github_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, flags=re.M)}
    broken = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):          # http:, https:, mailto:
            continue
        path, _, fragment = target.partition("#")
        if not path:
            if fragment not in anchors:
                broken.append(target)
            continue
        if path.startswith("/") or not (ROOT / unquote(path)).exists():
            broken.append(target)
    assert not broken, f"README.md links to missing files or anchors: {broken}"
    assert re.search(r"\]\(docs/", text), "README.md links no docs page"
