"""Every page of docs/ runs as written (as the README: ``tests/doc_runs.py``), and every
relative link of the README and docs/ points to a file that exists, and to a heading that
exists when it names one."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.doc_runs import DOCS, ROOT, check, param, steps_of

PAGES = sorted(str(p.relative_to(ROOT)) for p in DOCS.glob("*.md"))
STEPS = [s for page in PAGES for s in steps_of(page)]
LINKED = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def test_docs_have_steps():
    assert {s.page for s in STEPS} >= {"docs/tutorial.md", "docs/reward.md", "docs/cli.md"}


@pytest.mark.parametrize("step", [param(s) for s in STEPS])
def test_docs_step_runs(step, doc_pages):
    check(doc_pages[step.page].result(step.index), step)


def slug(heading: str) -> str:
    """The anchor GitHub and mkdocs give a heading: ``1. The data`` -> ``1-the-data``."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    return {slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.M)}


def links(path: Path) -> list[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    return re.findall(r"\]\(([^)\s]+)\)", text)


def test_slug_is_githubs():
    assert slug("Data files: `collect`, `info`, `convert`, `clean`") == (
        "data-files-collect-info-convert-clean"
    )
    assert slug("1. The data") == "1-the-data"


@pytest.mark.parametrize("path", LINKED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_exists(path):
    assert links(path) or path.name != "README.md"
    broken = []
    for target in links(path):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            broken.append(f"{target}: no file {dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading with the anchor #{anchor} in {dest.name}")
    assert not broken, f"{path.relative_to(ROOT)}: " + "; ".join(broken)


@pytest.mark.slow
def test_make_docs_builds_the_site(tmp_path):
    """``make docs``'s build: strict, so a broken link or an unreadable docstring fails."""
    pytest.importorskip("mkdocstrings", reason="the [docs] extra is not installed")
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert "lstd_mu" in (tmp_path / "api" / "index.html").read_text()
    assert "ApprenticeshipLearner" in (tmp_path / "api" / "irl" / "index.html").read_text()
    assert (tmp_path / "index.html").exists() and (tmp_path / "tutorial" / "index.html").exists()


@pytest.mark.parametrize("path", LINKED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_code_fence_is_closed(path):
    """An unclosed fence swallows the rest of the page (and its steps, unseen by the tests)."""
    fences = [
        i for i, line in enumerate(path.read_text().splitlines(), 1) if line.startswith("```")
    ]
    assert len(fences) % 2 == 0, f"{path.relative_to(ROOT)}: a fence opened at line {fences[-1]}"
