"""The quality report's solver / reward section (issue 21) from rows written by hand."""

from __future__ import annotations

from benchmarks.quality import TASKS, report
from benchmarks.quality.methods import (
    DEFAULT_METHOD,
    FINAL_ALWAYS,
    FINAL_METHOD,
    TRUE_FQI,
    TRUE_REWARD,
)


def test_control_section_splits_the_gap_by_solver_and_reward():
    values = {"expert": (500.0, 500.0), "bc": (480.0, 500.0), DEFAULT_METHOD: (200.0, 300.0),
              TRUE_REWARD: (400.0, 420.0), FINAL_METHOD: (300.0, 300.0),
              FINAL_ALWAYS: (100.0, 300.0), TRUE_FQI: (450.0, 470.0)}  # fmt: skip
    rows = [dict(task="cartpole", setting="expert_episodes=5", method=m, seed=seed,
                 metric="return", value=v[seed], note="")
            for m, v in values.items() for seed in (0, 1)]  # fmt: skip
    lines = report.control_section(report.Table(rows), {"cartpole": TASKS["cartpole"]})
    assert lines[-2] == (
        # expert 500, BC 490; LSPI: the default 250 = 500 - solver 90 - reward 160 (true 410);
        # FQI: guarded 300 (unguarded 200) = 500 - solver 40 - reward 160 (true 460)
        "| cartpole | expert_episodes=5 | 500.0 | 490.0 | 250.0 | 90.0 / 160.0 | 410.0 "
        "| 300.0 | 200.0 | 40.0 / 160.0 | 460.0 |"
    )
    assert lines[-4].count("|") == lines[-2].count("|")  # the header's columns
    no_fqi = [r for r in rows if r["method"] != TRUE_FQI]
    assert report.control_section(report.Table(no_fqi), {"cartpole": TASKS["cartpole"]}) == []
