"""docs/tutorial.md runs as written, and its table holds what the commands print."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TUTORIAL = ROOT / "docs" / "tutorial.md"


def table_rows(text: str) -> dict[str, tuple[float, float]]:
    """``policy name -> (mean return, share reaching the goal)`` from the tutorial's table."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[3].endswith("%"):
            rows[cells[0]] = (float(cells[1]), float(cells[3][:-1]) / 100)
    return rows


@pytest.fixture(scope="module")
def tutorial_run(doc_pages):
    """Every step of the tutorial, run as the user does (``tests/doc_runs.py``)."""
    page = doc_pages["docs/tutorial.md"]
    page.run_all()
    outputs = []
    for step in page.steps:
        res = page.results[step.index]
        assert res.returncode == 0, (step.text, res.stdout, res.stderr)
        outputs.append((step.text, res.stdout + res.stderr))
    return page.folder, outputs


def test_every_command_of_the_tutorial_runs(tutorial_run):
    folder, outputs = tutorial_run
    assert len(outputs) == 7
    assert (folder / "learnt" / "policy.json").exists() and (folder / "mountaincar.png").exists()
    learn_09 = next(out for cmd, out in outputs if "--out learnt-09" in cmd)
    assert "much shorter than the expert's episodes" in learn_09


def test_the_tutorial_table_is_what_evaluate_measured(tutorial_run):
    folder, _ = tutorial_run
    results = json.loads((folder / "eval.json").read_text())["results"]
    names = {
        "learnt (iteration 5, agreement rule)": "learnt",
        "expert (scripted)": "expert",
        "first learnt policy (iteration 1)": "first",
        "learnt with gamma 0.9": "gamma-0.9",
        "random actions": "random",
    }
    rows = table_rows(TUTORIAL.read_text())
    assert set(rows) == set(names)
    for label, key in names.items():
        mean, share = rows[label]
        got = results[key]
        # the expert and random are exact (seeded); learnt policies may differ in the last
        # digits of LSPI's arithmetic on another BLAS, so they get a tolerance
        tol = 0.06 if key in ("expert", "random") else 5.0
        assert abs(got["mean"] - mean) <= tol, (label, got["mean"], mean)
        assert abs(got["share_terminated"] - share) <= (0.0 if tol < 1 else 0.03), label
