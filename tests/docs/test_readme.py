"""The README: short, its set-up gives a new shell the environment, every step runs.

How and where the steps run (a new shell after the set-up line, the files the user
brings, the skipped ones and why): ``tests/doc_runs.py``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.doc_runs import (
    README,
    VENV,
    check,
    new_shell,
    param,
    run_in_shell,
    setup_lines,
    steps_of,
)

STEPS = steps_of("README.md")


def test_readme_has_examples():
    kinds = {s.kind for s in STEPS}
    assert kinds == {"bash", "python"}


def test_readme_is_under_150_lines():
    n = len(README.read_text().splitlines())
    assert n < 150, f"README.md: expected under 150 lines (the rest in docs/), got {n}"


def test_the_setup_is_make_install_then_activate():
    assert setup_lines() == ["make install", "source .venv/bin/activate"]


def test_a_new_shell_after_the_setup_has_the_environment(doc_pages, tmp_path):
    """What the issue met: after the set-up, ``lstdmu`` and the dependencies are there."""
    if not new_shell():
        pytest.skip(f"no {VENV} (run `make install`, the README's set-up)")
    script = "command -v lstdmu; command -v python; python -c 'import gymnasium, lstdmu'"
    res = run_in_shell(script, tmp_path, doc_pages.home)
    assert res.returncode == 0, res.stderr
    lstdmu_path, python_path = res.stdout.split()
    for path in (lstdmu_path, python_path):
        assert Path(path).parent.resolve() == (VENV / "bin").resolve(), res.stdout


@pytest.mark.parametrize("step", [param(s) for s in STEPS])
def test_readme_step_runs(step, doc_pages):
    check(doc_pages["README.md"].result(step.index), step)


def test_the_readme_table_is_the_tutorials():
    """The README shows the tutorial's measured table; the tutorial's test checks it."""

    def rows(text: str) -> list[str]:
        return [line for line in text.splitlines() if line.startswith("| ") and "%" in line]

    tutorial = (README.parent / "docs" / "tutorial.md").read_text()
    assert rows(README.read_text()) and rows(README.read_text()) == rows(tutorial)
