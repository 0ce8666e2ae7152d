"""The repository stands alone: its Markdown links resolve, and nothing points outside it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.helpers import REPO

SKIP_DIRS = {".git", ".venv", "runs", "out", "build", "dist", "__pycache__", ".hypothesis"}
SKIP_DIRS |= {".pytest_cache", ".mypy_cache", ".ruff_cache"}
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
OUTSIDE = re.compile(r"\.\./" + "shared|" + "shared/" + "spec/")  # split so this file does not match


def _files(suffixes: set[str]) -> list[Path]:
    return sorted(
        p
        for p in REPO.rglob("*")
        if p.is_file() and p.suffix in suffixes and not SKIP_DIRS & set(p.relative_to(REPO).parts)
    )


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    out: set[str] = set()
    fenced = False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (m := re.match(r"#{1,6}\s+(.*)", line)):
            out.add(_slug(m.group(1)))
    return out


@pytest.mark.parametrize("doc", _files({".md"}), ids=lambda p: p.relative_to(REPO).as_posix())
def test_relative_links_resolve(doc: Path):
    broken = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        if not dest.exists() or (anchor and dest.suffix == ".md" and anchor not in _anchors(dest)):
            broken.append(target)
    assert broken == [], f"{doc.relative_to(REPO)}: broken links {broken}"


def test_nothing_points_outside_the_repository():
    suffixes = {".md", ".py", ".toml", ".json5", ".yaml", ".yml", ".cfg", ".txt", ""}
    offenders = []
    for path in _files(suffixes):
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        if OUTSIDE.search(text):
            offenders.append(path.relative_to(REPO).as_posix())
    assert offenders == [], f"files that cite the spec outside the repository: {offenders}"
