"""The documentation: the mkdocs site builds with every link and anchor resolved, the README stays a
quickstart, and nothing points users outside the repository. Fast, no GPU."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
README_MAX_LINES = 200

LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
"""A markdown link's target: ``[text](target)`` or ``[text](target "title")``."""


def user_files() -> list[Path]:
    return [README, *sorted(DOCS.rglob("*.md"))]


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None,
                    reason="mkdocs is not installed (pip install 'mkdocs>=1.6'): the site cannot be built")
def test_mkdocs_builds_strict(tmp_path):
    """``mkdocs build --strict`` fails on any warning; mkdocs.yml turns missing pages, unknown links and
    missing anchors into warnings, so every link between pages resolves."""
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                          "-d", str(tmp_path / "site")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "site" / "index.html").exists()


def test_readme_is_a_quickstart():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


@pytest.mark.parametrize("path", user_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_pointer_outside_the_project(path):
    """The project stands alone: users are never sent to the shared spec folder or its contract."""
    text = path.read_text(encoding="utf-8")
    for needle in ("shared/", "contract.md"):
        assert needle not in text, f"{path.relative_to(ROOT)} mentions {needle!r}"


def test_readme_links_exist():
    """Every relative link of the README points to a file of the repository (anchors aside)."""
    missing = []
    for target in LINK.findall(README.read_text(encoding="utf-8")):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # http:, https:, mailto: ... and anchors within the README
        path = target.split("#", 1)[0]
        if not (README.parent / path).exists():
            missing.append(target)
    assert not missing, f"README.md links to missing files: {missing}"
