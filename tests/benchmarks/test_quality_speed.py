"""benchmarks.quality_speed's comparison of a job's rows before and after."""

from __future__ import annotations

import math

from benchmarks.quality_speed import compare, main


def _row(method: str, metric: str, value: float, note: str = "") -> dict:
    return dict(task="cartpole", setting="expert_episodes=1", method=method, seed=0,
                metric=metric, value=value, note=note)  # fmt: skip


def test_compare_ignores_fit_seconds_and_matches_nan_failures():
    before = [_row("bc", "return", 42.5), _row("bc", "fit_seconds", 1.0),
              _row("mwal", "failed", math.nan, "LinAlgError: x")]  # fmt: skip
    after = [_row("bc", "return", 42.5), _row("bc", "fit_seconds", 0.5),
             _row("mwal", "failed", math.nan, "LinAlgError: x")]  # fmt: skip
    assert compare(before, after) == []


def test_compare_names_changed_missing_and_extra_rows():
    before = [_row("bc", "return", 42.5), _row("csi", "return", 10.0),
              _row("mwal", "failed", math.nan, "a")]  # fmt: skip
    after = [_row("bc", "return", 42.500000000000007), _row("scirl", "return", 1.0),
             _row("mwal", "failed", math.nan, "b")]  # fmt: skip
    diff = compare(before, after)
    assert len(diff) == 4
    assert any("'bc'" in d and "42.5 -> 42.50000000000001" in d for d in diff)
    assert any(d.startswith("only before:") and "'csi'" in d for d in diff)
    assert any(d.startswith("only after:") and "'scirl'" in d for d in diff)
    assert any("'mwal'" in d for d in diff)  # the same NaN, another note


def test_a_tree_without_src_is_a_user_error(tmp_path, capsys):
    assert main(["--before", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --before: expected a tree with src/") and err.count("\n") == 1
