"""One JSON reader with a nesting and size limit, wired into every file and option read."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError
from lstdmu._json import MAX_JSON_DEPTH, loads_limited, nesting_depth, read_json
from lstdmu.cli import app
from lstdmu.experiments import sweep
from lstdmu.experiments.sweep import Task, run_path, run_sweep
from lstdmu.policies import TabularPolicy
from lstdmu.policies.serialize import load_policy, save_policy

DEEP = "[" * 100_000 + "]" * 100_000  # valid JSON, far past Python's recursion limit


def _loop_depth(text: str) -> int:
    """The nesting depth by a plain character loop (strings and escapes skipped)."""
    depth = best = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth -= 1
    return best


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(alphabet='[]{}"\\ab\n\u00e9'),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text('[]{}"\\k'), inner),
    max_leaves=30,
)


@given(_json_values)
def test_depth_counting_skips_strings_with_brackets_and_escaped_quotes(value):
    text = json.dumps(value, ensure_ascii=False)
    assert nesting_depth(text.encode()) == _loop_depth(text)
    assert loads_limited(text, "doc") == value


def test_depth_limit_is_exact():
    ok = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert loads_limited(ok, "doc") is not None
    deeper = "[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1)
    with pytest.raises(DataError, match=rf"doc: expected JSON nested at most {MAX_JSON_DEPTH}"):
        loads_limited(deeper, "doc")
    with pytest.raises(DataError, match="nested at most"):
        loads_limited(DEEP, "doc")
    # brackets inside a string are no nesting
    assert loads_limited(json.dumps({"s": "[" * 1000 + '\\"'}), "doc") == {"s": "[" * 1000 + '\\"'}


def test_size_cap_bad_utf8_and_bad_json(tmp_path, monkeypatch):
    with pytest.raises(DataError, match="at most 10 bytes"):
        loads_limited("[1, 2, 3, 4, 5]", "doc", max_bytes=10)
    path = tmp_path / "x.json"
    path.write_text(json.dumps(list(range(100))))
    monkeypatch.setenv("LSTDMU_MAX_JSON_BYTES", "50")
    with pytest.raises(DataError, match=r"x\.json: expected a JSON file of at most 50 bytes"):
        read_json(path)
    monkeypatch.setenv("LSTDMU_MAX_JSON_BYTES", "-1")
    with pytest.raises(DataError, match="LSTDMU_MAX_JSON_BYTES: expected a positive integer"):
        read_json(path)
    monkeypatch.delenv("LSTDMU_MAX_JSON_BYTES")
    assert read_json(path) == list(range(100))
    with pytest.raises(DataError, match="doc: expected UTF-8 JSON text"):
        loads_limited(b'{"a": "\xff"}', "doc")
    with pytest.raises(DataError, match="doc: expected valid JSON"):
        loads_limited('{"a": ', "doc")


# ------------------------------------------------------------------ every place wired
def test_a_deeply_nested_run_file_is_set_aside_and_recomputed(tmp_path):
    tasks = [
        Task(key=f"demo/v/x=1/run={r:03d}", fn="lstdmu.experiments.sweep.demo:demo_task",
             params={"figure": "demo", "variant": "v", "x": 1, "run": r, "n": 25}, seed=r)
        for r in range(2)
    ]  # fmt: skip
    reference = run_sweep(tasks, tmp_path / "out", progress=False)
    victim = run_path(tmp_path / "out", tasks[1].key)
    victim.write_text(DEEP)
    messages: list[str] = []
    assert run_sweep(tasks, tmp_path / "out", progress=False, notify=messages.append) == reference
    assert len(messages) == 1 and "not valid JSON" in messages[0] and "nested" in messages[0]
    assert json.loads(victim.read_text())["key"] == tasks[1].key


def test_a_deeply_nested_lock_file_is_taken_over(tmp_path):
    (tmp_path / sweep.LOCK_NAME).write_text(DEEP)
    messages: list[str] = []
    with sweep.folder_lock(tmp_path, notify=messages.append):
        assert json.loads((tmp_path / sweep.LOCK_NAME).read_text())["pid"] == os.getpid()
    assert len(messages) == 1 and "took over the stale lock of another process" in messages[0]


def test_report_on_a_deeply_nested_config_json_is_one_error_line(tmp_path):
    (tmp_path / "results.csv").write_text("figure,variant,x,run,seed,metric,value\n")
    (tmp_path / "config.json").write_text(DEEP)
    r = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert r.exit_code == 2, r.output
    assert r.output.startswith("error:") and "config.json" in r.output and "nested" in r.output
    assert "Traceback" not in r.output and r.output.count("error:") == 1


def test_collect_with_deeply_nested_reset_options_is_one_error_line(tmp_path):
    r = CliRunner().invoke(
        app,
        ["collect", "lstdmu/GridWorld-v0", "--reset-options", DEEP, "--out",
         str(tmp_path / "x.npz")],
    )  # fmt: skip
    assert r.exit_code == 2, r.output
    assert r.output.startswith("error: --reset-options: expected a JSON object")
    assert "nested" in r.output and "Traceback" not in r.output
    assert len(r.output) < 2000  # the option's text is not echoed whole
    assert not (tmp_path / "x.npz").exists()


def test_deeply_nested_policy_and_results_files_are_refused(tmp_path):
    path = save_policy(TabularPolicy(np.zeros(3, dtype=np.int64), n_actions=2), tmp_path / "p")
    path.write_text(DEEP)
    with pytest.raises(DataError, match=r"p\.json: expected a JSON document .*nested"):
        load_policy(path)
    from lstdmu.interaction.evaluation import load_results

    (tmp_path / "eval.json").write_text(DEEP)
    with pytest.raises(DataError, match=r"eval\.json: expected a JSON document.*nested"):
        load_results(tmp_path / "eval.json")


def test_parquet_metadata_nested_deeply_is_refused(tmp_path):
    import pyarrow.parquet as pq

    from lstdmu import io as lio

    t = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_transitions=20, seed=0)
    path = lio.save(t, tmp_path / "p.parquet")
    table = pq.read_table(path)
    for key in (b"lstdmu.obs_shape", b"lstdmu.columns"):
        meta = dict(table.schema.metadata)
        meta[key] = DEEP.encode()
        pq.write_table(table.replace_schema_metadata(meta), tmp_path / "bad.parquet")
        with pytest.raises(DataError, match=key.decode()):
            lio.load(tmp_path / "bad.parquet")
