"""Tests of lstdmu.experiments.sweep: backends, resuming after a kill, failures, validation,
tables.

The task function is ``lstdmu.experiments.sweep.demo:demo_task``: it lives in the installed
package, so joblib's and Dask's worker processes import it whatever their ``sys.path``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from lstdmu.errors import DataError
from lstdmu.experiments import sweep
from lstdmu.experiments.sweep import (
    Task,
    TaskError,
    driver,
    read_table,
    run_path,
    run_sweep,
    store,
    validate_tasks,
    write_table,
)

DEMO = "lstdmu.experiments.sweep.demo:demo_task"
RUN_FIELDS = {
    "key",
    "fn",
    "params",
    "seed",
    "config_hash",
    "rows",
    "nonfinite",
    "elapsed_s",
    "finished_at",
    "digest",
}


def make_tasks(n_runs: int = 4, xs=(10, 20), variants=("lstd", "mc"), **extra) -> list[Task]:
    return [
        Task(
            key=f"demo/{v}/x={x}/run={r:03d}",
            fn=DEMO,
            params={"figure": "demo", "variant": v, "x": x, "run": r, "n": 25} | extra,
            seed=10_000 * j + 100 * x + r,
        )
        for j, v in enumerate(variants)
        for x in xs
        for r in range(n_runs)
    ]


def done_files(out: Path) -> list[Path]:
    return sorted(p for p in (out / "runs").rglob("*.json") if not p.name.startswith("."))


def n_calls(calls_dir: Path) -> int:
    return len(list(calls_dir.iterdir())) if calls_dir.exists() else 0


def other_task(params, seed):  # a second valid fn, resolved in this process (serial only)
    return [{"metric": "m", "value": float(seed)}]


def bad_rows_task(params, seed):
    return [{"metric": "m", "value": np.zeros(2)}]


@pytest.fixture(scope="module")
def dask_address():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    ) as cluster:
        yield cluster.scheduler_address


# ----------------------------------------------------------------------------- backends
def test_backends_give_identical_rows_in_task_order(tmp_path, dask_address):
    tasks = make_tasks()
    for i in range(0, len(tasks), 2):  # so that parallel runs finish out of task order
        tasks[i] = dataclasses.replace(tasks[i], params=tasks[i].params | {"sleep": 0.05})
    serial = run_sweep(tasks, tmp_path / "serial", progress=False)
    joblib_ = run_sweep(tasks, tmp_path / "joblib", jobs=2, progress=False)
    dask_ = run_sweep(tasks, tmp_path / "dask", scheduler=dask_address, progress=False)

    assert len(serial) == 5 * len(tasks)
    assert json.dumps(serial) == json.dumps(joblib_) == json.dumps(dask_)  # bit for bit
    assert serial == joblib_ == dask_
    # task order, not completion order; run_sweep adds no column
    order = [(r["variant"], r["x"], r["run"]) for r in serial[::5]]
    assert order == [(t.params["variant"], t.params["x"], t.params["run"]) for t in tasks]
    assert set(serial[0]) == {"figure", "variant", "x", "run", "seed", "metric", "value"}
    assert [r["seed"] for r in serial[::5]] == [t.seed for t in tasks]
    # seeds matter: different runs give different values
    assert len({r["value"] for r in serial if r["metric"] == "norm"}) == len(tasks)

    for name in ("serial", "joblib", "dask"):
        write_table(run_sweep(tasks, tmp_path / name, progress=False), tmp_path / f"{name}.csv")
    text = (tmp_path / "serial.csv").read_bytes()
    assert text == (tmp_path / "joblib.csv").read_bytes() == (tmp_path / "dask.csv").read_bytes()


def test_workers_run_with_one_blas_thread(tmp_path, dask_address):
    names = ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"]
    tasks = make_tasks(n_runs=2, variants=("env",), env=names)
    for kwargs in ({"jobs": 2}, {"scheduler": dask_address}):
        rows = run_sweep(tasks, tmp_path / next(iter(kwargs)), progress=False, **kwargs)
        env = [r for r in rows if r["metric"].startswith("env:")]
        assert len(env) == len(names) * len(tasks)
        assert {r["value"] for r in env} == {"1"}, kwargs
    # the knob reaches joblib's workers (on a 2-core machine joblib's own default is 1 too)
    rows = run_sweep(tasks, tmp_path / "three", jobs=2, blas_threads=3, progress=False)
    assert {r["value"] for r in rows if r["metric"].startswith("env:")} == {"3"}


def test_run_file_layout_and_contents(tmp_path):
    task = Task("fig1/lstd/x=10/run=003", DEMO, {"x": 10, "run": 3, "n": 5}, seed=7)
    rows = run_sweep([task], tmp_path, progress=False)
    path = tmp_path / "runs" / "fig1" / "lstd" / "x=10" / "run=003.json"
    assert run_path(tmp_path, task.key) == path
    assert [p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()] == [
        path.relative_to(tmp_path)
    ]  # no temporary file left behind
    record = json.loads(path.read_text())
    assert set(record) == RUN_FIELDS
    assert (record["key"], record["fn"], record["params"], record["seed"]) == (
        task.key,
        task.fn,
        task.params,
        task.seed,
    )
    assert record["rows"] == rows
    assert record["elapsed_s"] >= 0
    assert record["finished_at"].endswith("+00:00")
    assert record["config_hash"] == sweep.config_hash(task.fn, task.params)
    assert record["nonfinite"] == []
    assert len(record["digest"]) == 64


def test_interrupted_write_leaves_no_run_file(tmp_path, monkeypatch):
    tasks = make_tasks(n_runs=3, variants=("v",), xs=(1,))
    real_replace, calls = os.replace, []

    def interrupted_replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:  # the process "dies" between writing and renaming run 2
            raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", interrupted_replace)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(tasks, tmp_path, progress=False)
    monkeypatch.undo()
    assert [json.loads(p.read_text())["key"] for p in done_files(tmp_path)] == [tasks[0].key]
    assert list(tmp_path.rglob("*.tmp")) == []  # the temporary file was removed
    assert run_sweep(tasks, tmp_path, progress=False) == run_sweep(
        tasks, tmp_path / "again", progress=False
    )


# ----------------------------------------------------------------------------- resuming
KILLED_SWEEP = """
import json, sys
from lstdmu.experiments.sweep import Task, run_sweep
tasks = [Task(**d) for d in json.load(open(sys.argv[1]))]
run_sweep(tasks, sys.argv[2], progress=False)
"""


def test_killed_sweep_resumes_to_the_same_table(tmp_path):
    calls = tmp_path / "calls"
    tasks = make_tasks(n_runs=4, xs=(1, 2), sleep=0.1, calls_dir=str(calls))  # 16 tasks
    spec = tmp_path / "tasks.json"
    spec.write_text(json.dumps([dataclasses.asdict(t) for t in tasks]))
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_SWEEP, str(spec), str(out)])
    try:
        deadline = time.monotonic() + 30
        while len(done_files(out) if out.exists() else []) < 3:
            assert proc.poll() is None, "the sweep ended before it was killed"
            assert time.monotonic() < deadline
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    present = done_files(out)
    assert 3 <= len(present) < len(tasks)
    for path in present:  # every run file is complete
        record = json.loads(path.read_text())
        assert set(record) == RUN_FIELDS
        assert run_path(out, record["key"]) == path
        assert len(record["rows"]) == 5
    # a half-written temporary file (as a kill during a write leaves) is not a done run
    last = tasks[-1]
    assert not run_path(out, last.key).exists()
    partial = run_path(out, last.key).with_name(f".{run_path(out, last.key).name}.abc123.tmp")
    partial.parent.mkdir(parents=True, exist_ok=True)
    partial.write_text('{"key": "' + last.key + '", "rows": [{"met')

    before = n_calls(calls)
    assert (out / sweep.LOCK_NAME).exists()  # the killed process could not remove its lock
    with pytest.warns(sweep.SweepWarning, match=f"stale lock of process {proc.pid}"):
        resumed = run_sweep(tasks, out, progress=False)
    assert n_calls(calls) - before == len(tasks) - len(present)  # only the missing runs
    assert len(done_files(out)) == len(tasks)
    assert json.loads(run_path(out, last.key).read_text())["key"] == last.key

    reference = run_sweep(tasks, tmp_path / "reference", progress=False)
    assert resumed == reference
    write_table(resumed, tmp_path / "resumed.csv")
    write_table(reference, tmp_path / "reference.csv")
    assert (tmp_path / "resumed.csv").read_bytes() == (tmp_path / "reference.csv").read_bytes()


def test_rerun_of_a_done_sweep_runs_nothing(tmp_path):
    calls = tmp_path / "calls"
    tasks = make_tasks(n_runs=3, calls_dir=str(calls))
    first = run_sweep(tasks, tmp_path / "out", progress=False)
    assert n_calls(calls) == len(tasks)
    stamps = {p: p.stat().st_mtime_ns for p in done_files(tmp_path / "out")}
    for jobs in (1, 2):
        assert run_sweep(tasks, tmp_path / "out", jobs=jobs, progress=False) == first
    assert n_calls(calls) == len(tasks)
    assert {p: p.stat().st_mtime_ns for p in done_files(tmp_path / "out")} == stamps


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"params": {"x": 10, "n": 26}}, "params.n: stored 25, task 26"),
        ({"params": {"x": 10.0}}, "params.x: stored 10, task 10.0"),
        ({"params": {"extra": 1}}, "params.extra"),
        ({"seed": 12345}, "seed: stored"),
        ({"fn": f"{__name__}:other_task"}, "fn: stored 'lstdmu.experiments.sweep.demo:demo_task'"),
    ],
)
def test_changed_config_in_the_same_folder_raises(tmp_path, change, named):
    calls = tmp_path / "calls"
    tasks = make_tasks(n_runs=2, calls_dir=str(calls))
    run_sweep(tasks, tmp_path, progress=False)
    victim = tasks[1]
    changed = dataclasses.replace(
        victim,
        params=victim.params | change.get("params", {}),
        seed=change.get("seed", victim.seed),
        fn=change.get("fn", victim.fn),
    )
    new = Task("demo/new/run=000", DEMO, {"calls_dir": str(calls)}, seed=1)
    with pytest.raises(DataError, match="holds results of another config") as info:
        run_sweep([tasks[0], changed, *tasks[2:], new], tmp_path, progress=False)
    assert isinstance(info.value, ValueError)
    assert repr(victim.key) in str(info.value)
    assert named in str(info.value)
    assert n_calls(calls) == len(tasks)  # raised before running anything
    assert not run_path(tmp_path, new.key).exists()


def _flip_digit(text: str) -> str:
    """Change one digit of the first float value in the rows, the last one whose change
    gives a different float (a 17th digit can change and parse to the same float)."""
    i = text.index('"value": ') + len('"value": ')
    j = i
    while text[j] not in ",\n}":
        j += 1
    number = text[i:j]
    for k in sorted((n for n, ch in enumerate(number) if ch.isdigit()), reverse=True):
        flipped = number[:k] + str((int(number[k]) + 1) % 10) + number[k + 1 :]
        if float(flipped) != float(number):
            return text[:i] + flipped + text[j:]
    raise AssertionError(f"no digit of {number} changes its value")


def _meaning_of(text: str) -> str:
    """What a run file's text says: its parsed JSON in a canonical form (NaN included)."""
    try:
        return json.dumps(json.loads(text), sort_keys=True)
    except ValueError:
        return "not JSON: " + text


def _meaning(path: Path) -> str:
    if path.is_dir():
        return "a directory"
    try:
        return _meaning_of(path.read_text())
    except UnicodeDecodeError:
        return "not UTF-8"


def _edit_record(fn):
    def edit(path: Path) -> None:
        record = json.loads(path.read_text())
        fn(record)
        path.write_text(json.dumps(record, indent=1))

    return edit


def _resign(fn):
    """Edit a record and give it a valid digest again (only the other checks can catch it)."""

    def edit(path: Path) -> None:
        record = json.loads(path.read_text())
        fn(record)
        record["digest"] = store._digest(record)
        path.write_text(json.dumps(record, indent=1))

    return edit


def _times_1000(record):
    record["rows"][0]["value"] *= 1000


def _nan(record):
    record["rows"][0]["value"] = math.nan


def _make_dir(path: Path) -> None:
    path.unlink()
    path.mkdir()


TAMPERS = {  # name: (tamper, words of the reason)
    "value x 1000": (_edit_record(_times_1000), "does not match its digest"),
    "value set to NaN": (_edit_record(_nan), "does not match its digest"),
    "one digit flipped": (lambda p: p.write_text(_flip_digit(p.read_text())), "digest"),
    "rows: []": (_edit_record(lambda r: r.update(rows=[])), "does not match its digest"),
    "rows: 'abc'": (_edit_record(lambda r: r.update(rows="abc")), "digest"),
    "row without figure": (_edit_record(lambda r: r["rows"][0].pop("figure")), "digest"),
    "seed changed": (_edit_record(lambda r: r.update(seed=r["seed"] + 1)), "digest"),
    "digest removed": (_edit_record(lambda r: r.pop("digest")), "no digest"),
    "not JSON": (lambda p: p.write_text('{"key": '), "not valid JSON"),
    "not UTF-8": (lambda p: p.write_bytes(b"\xff\xfe{}"), "not valid JSON"),
    "a JSON list": (lambda p: p.write_text("[1, 2]"), "expected a JSON object"),
    "empty file": (lambda p: p.write_text(""), "not valid JSON"),
    "a directory": (_make_dir, "a directory where a run file should be"),
    "re-signed NaN": (_resign(_nan), "where a finite number was stored"),
    "re-signed rows 'abc'": (_resign(lambda r: r.update(rows="abc")), "expected a list"),
    "re-signed row without figure": (
        _resign(lambda r: r["rows"][0].pop("figure")),
        "missing ['figure']",
    ),
    "re-signed array value": (
        _resign(lambda r: r["rows"][0].update(value=[1.0])),
        "got list",
    ),
    "re-signed other key": (_resign(lambda r: r.update(key="demo/x")), "run file of task"),
    "re-signed config_hash": (_resign(lambda r: r.update(config_hash="0" * 64)), "config_hash"),
}


@pytest.mark.parametrize("kind", list(TAMPERS))
def test_tampered_run_file_is_set_aside_and_recomputed(tmp_path, kind):
    tamper, reason = TAMPERS[kind]
    calls = tmp_path / "calls"
    tasks = make_tasks(n_runs=2, xs=(1,), variants=("v",), calls_dir=str(calls))
    reference = run_sweep(tasks, tmp_path / "reference", progress=False)
    out = tmp_path / "out"
    run_sweep(tasks, out, progress=False)
    victim = run_path(out, tasks[1].key)
    before_text = victim.read_text()
    tamper(victim)
    assert _meaning(victim) != _meaning_of(before_text)  # the file now says something else
    messages: list[str] = []
    before = n_calls(calls)
    rows = run_sweep(
        tasks, out, progress=False, notify=messages.append, columns=("figure", "metric")
    )
    assert rows == reference  # the bad file was not used
    assert n_calls(calls) - before == 1  # only its run was recomputed
    assert len(messages) == 1 and str(victim) in messages[0] and reason in messages[0], messages
    assert os.path.lexists(victim.with_name(victim.name + ".corrupt"))  # kept for inspection
    assert json.loads(victim.read_text())["key"] == tasks[1].key  # a good file in its place
    # the default notification is a warning
    tamper(victim)
    with pytest.warns(sweep.SweepWarning, match="kept aside as run=001.json.2.corrupt"):
        assert run_sweep(tasks, out, progress=False, columns=("figure", "metric")) == reference


def test_flipped_digit_always_changes_the_value():
    # 0.37024106564971776 and ...77 are one float: a last-digit flip can mean nothing
    rng = np.random.default_rng(16)
    values = [0.37024106564971776, 0.1, 1e-300, 123456.0, *rng.random(200).tolist()]
    for v in values:
        text = json.dumps({"rows": [{"value": v}]})
        assert json.loads(_flip_digit(text))["rows"][0]["value"] != v, v


def test_many_bad_run_files_are_named_then_counted(tmp_path):
    tasks = make_tasks(n_runs=7)  # 28 tasks
    run_sweep(tasks, tmp_path, progress=False)
    for path in done_files(tmp_path):
        _edit_record(_times_1000)(path)
    messages: list[str] = []
    run_sweep(tasks, tmp_path, progress=False, notify=messages.append)
    assert len(messages) == 11
    assert all("does not match its digest" in m for m in messages[:10])
    assert messages[10].startswith("and 18 more run files") and "digest" in messages[10]
    assert len(list((tmp_path / "runs").rglob("*.corrupt"))) == 28


def test_nonfinite_values_are_recorded_and_verified(tmp_path):
    task = Task("nan/run=000", f"{__name__}:nan_task", {}, seed=3)
    first = run_sweep([task], tmp_path, progress=False)
    record = json.loads(run_path(tmp_path, task.key).read_text())
    assert record["nonfinite"] == [[0, "value"], [1, "value"]]
    again = run_sweep([task], tmp_path, progress=False, notify=pytest.fail)  # reused as is
    assert repr(again) == repr(first) == repr([{"value": math.nan}, {"value": -math.inf}])


def nan_task(params, seed):
    return [{"value": math.nan}, {"value": -math.inf}]


def test_task_row_missing_a_required_column_fails(tmp_path):
    task = Task("cols/run=000", DEMO, {}, seed=1)
    with pytest.raises(TaskError, match="missing \\['nope'\\]"):
        run_sweep([task], tmp_path, progress=False, columns=("figure", "nope"))
    assert not run_path(tmp_path, task.key).exists()


# ----------------------------------------------------------------------------- lock
HOLD_LOCK = """
import sys, time
from lstdmu.experiments.sweep import folder_lock
with folder_lock(sys.argv[1], {"who": "holder"}):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_folder_lock_refuses_a_second_process_and_takes_over_a_stale_lock(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "locked"
        info = json.loads((tmp_path / sweep.LOCK_NAME).read_text())
        assert info["pid"] == proc.pid and info["settings"] == {"who": "holder"}
        with pytest.raises(DataError, match=f"held by process {proc.pid} on .*holder"):
            run_sweep(make_tasks(n_runs=1), tmp_path, progress=False)
        assert not (tmp_path / "runs").exists()
    finally:
        proc.kill()
        proc.wait()
    # the holder died without removing its lock file: the next sweep takes it over
    assert (tmp_path / sweep.LOCK_NAME).exists()
    messages: list[str] = []
    run_sweep(make_tasks(n_runs=1), tmp_path, progress=False, notify=messages.append)
    assert len(messages) == 1 and f"stale lock of process {proc.pid}" in messages[0]
    assert "is not running" in messages[0]
    assert not (tmp_path / sweep.LOCK_NAME).exists()  # removed on exit
    with sweep.folder_lock(tmp_path), sweep.folder_lock(tmp_path):  # re-entrant
        run_sweep(make_tasks(n_runs=1), tmp_path, progress=False)


def test_unreachable_scheduler_fails_fast_naming_it(tmp_path):
    pytest.importorskip("distributed")
    start = time.monotonic()
    with pytest.raises(DataError, match="tcp://127.0.0.1:1"):
        run_sweep(
            make_tasks(n_runs=1),
            tmp_path,
            scheduler="tcp://127.0.0.1:1",
            progress=False,
            connect_timeout=1.0,
        )
    assert not list((tmp_path / "runs").rglob("*.json"))
    assert time.monotonic() - start < 60  # not distributed's 30 s default per attempt


# ----------------------------------------------------------------------------- failures
@pytest.mark.parametrize("backend", ["serial", "joblib", "dask"])
def test_failing_task_raises_with_its_key_and_finished_runs_stay(tmp_path, backend, request):
    kwargs = {"serial": {}, "joblib": {"jobs": 2}}.get(backend)
    if kwargs is None:
        kwargs = {"scheduler": request.getfixturevalue("dask_address")}
    calls = tmp_path / "calls"
    tasks = make_tasks(n_runs=6, xs=(1,), variants=("v",), calls_dir=str(calls))
    # the failing task fails once the three before it are written (whichever worker ran them)
    after = [str(tmp_path / "out" / "runs"), 3]
    bad = dataclasses.replace(tasks[3], params=tasks[3].params | {"fail": True, "after": after})
    tasks[3] = bad
    with pytest.raises(TaskError, match=f"task '{bad.key}'.*demo task asked to fail") as info:
        run_sweep(tasks, tmp_path / "out", progress=False, **kwargs)
    assert info.value.key == bad.key
    assert isinstance(info.value.__cause__, RuntimeError)
    assert any("demo task asked to fail" in note for note in info.value.__notes__)

    # the runs that finished before the failure are on disk, complete; the failed one is not
    present = {json.loads(p.read_text())["key"] for p in done_files(tmp_path / "out")}
    assert {t.key for t in tasks[:3]} <= present
    assert bad.key not in present
    # fixing the failing run's config resumes: only what is missing runs
    fixed = [*tasks[:3], dataclasses.replace(bad, params=bad.params | {"fail": False}), *tasks[4:]]
    before = n_calls(calls)
    rows = run_sweep(fixed, tmp_path / "out", progress=False, **kwargs)
    assert n_calls(calls) - before == len(tasks) - len(present)
    assert [r["run"] for r in rows[::5]] == list(range(6))


def test_task_returning_bad_rows_raises_with_its_key(tmp_path):
    task = Task("bad/run=000", f"{__name__}:bad_rows_task", {}, seed=0)
    with pytest.raises(TaskError, match="'bad/run=000'.*ndarray"):
        run_sweep([task], tmp_path, progress=False)
    assert not run_path(tmp_path, task.key).exists()


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("task", "message"),
    [
        (Task("a/../b", DEMO, {}, 0), "not filesystem-safe"),
        (Task("a//b", DEMO, {}, 0), "not filesystem-safe"),
        (Task(".hidden", DEMO, {}, 0), "not filesystem-safe"),
        (Task("with space", DEMO, {}, 0), "not filesystem-safe"),
        (Task("ok", "lstdmu.experiments.sweep.demo.demo_task", {}, 0), "unknown fn"),
        (Task("ok", "lstdmu.no_such_module:f", {}, 0), "cannot import module"),
        (
            Task("ok", "lstdmu.experiments.sweep:no_such_function", {}, 0),
            "has no 'no_such_function'",
        ),
        (Task("ok", "lstdmu.experiments.sweep:TABLE_COLUMNS", {}, 0), "expected a function"),
        (Task("ok", DEMO, {"s": {1, 2}}, 0), "not JSON-serialisable.*set"),
        (Task("ok", DEMO, {"n": np.int64(3)}, 0), "not JSON-serialisable.*int64"),
        (Task("ok", DEMO, {"d": {1: "a"}}, 0), "str keys"),
        (Task("ok", DEMO, [1, 2], 0), "expected params as a dict"),
        (Task("ok", DEMO, {}, -1), "non-negative int"),
        (Task("ok", DEMO, {}, 1.0), "non-negative int"),
    ],
)
def test_invalid_tasks_raise_naming_the_task(tmp_path, task, message):
    with pytest.raises(DataError, match=message) as info:
        run_sweep([make_tasks(n_runs=1)[0], task], tmp_path, progress=False)
    assert isinstance(info.value, ValueError)
    assert f"task {task.key!r} (tasks[1])" in str(info.value)
    assert not (tmp_path / "runs").exists()  # nothing ran


def test_duplicate_keys_raise():
    tasks = make_tasks(n_runs=2)
    with pytest.raises(DataError, match=f"task '{tasks[0].key}'.*duplicate key"):
        validate_tasks([*tasks, tasks[0]])
    upper = dataclasses.replace(tasks[0], key=tasks[0].key.upper())
    with pytest.raises(DataError, match="differs only in case"):
        validate_tasks([*tasks, upper])
    with pytest.raises(DataError, match="jobs"):
        run_sweep(tasks, "unused", jobs=0)


# ----------------------------------------------------------------------------- tables
def test_table_round_trip_column_order_and_exact_floats(tmp_path):
    floats = [0.1, 1 / 3, 1e-300, 5e-324, 2.0**60, -0.0, 1.0, math.pi * 1e17, math.nan, -math.inf]
    rows = [
        {
            "value": v,
            "zeta": i,
            "metric": "mu_error",
            "alpha": f'text, with "quotes"\nand a newline {i}' if i % 2 else None,
            "x": 10 if i < 5 else 0.5,
            "seed": 2**40 + i,
            "variant": "lstd",
            "flag": i % 3 == 0,
        }
        for i, v in enumerate(floats)
    ]
    rows[2].pop("zeta")
    rows[4]["big"] = 123456789012345678901234567890
    csv_path, pq_path = tmp_path / "t" / "table.csv", tmp_path / "t" / "table.parquet"
    columns = write_table(rows, csv_path, pq_path)

    expected = ["variant", "x", "seed", "metric", "value", "alpha", "big", "flag", "zeta"]
    assert columns == expected
    assert csv_path.read_text().splitlines()[0] == ",".join(expected)
    assert sorted(p.name for p in csv_path.parent.iterdir()) == ["table.csv", "table.parquet"]

    back = read_table(csv_path)
    full = [{c: row.get(c) for c in expected} for row in rows]
    assert list(back[0]) == expected
    assert repr(back) == repr(full)  # repr: nan == nan, -0.0 distinct from 0.0
    assert [type(r["x"]) for r in back] == [int] * 5 + [float] * 5  # ints stay ints
    assert all(type(r["seed"]) is int for r in back)
    assert [r["value"].hex() for r in back] == [v.hex() for v in floats]  # exact floats
    assert [r["flag"] for r in back] == [i % 3 == 0 for i in range(10)]

    table = pq.read_table(pq_path)
    assert table.column_names == expected
    assert str(table.schema.field("value").type) == "double"
    assert str(table.schema.field("seed").type) == "int64"
    assert str(table.schema.field("x").type) == "double"  # ints and floats mixed
    assert str(table.schema.field("flag").type) == "bool"
    assert str(table.schema.field("big").type) == "string"  # beyond int64
    pq_rows = table.to_pylist()
    assert [r["value"].hex() for r in pq_rows] == [v.hex() for v in floats]
    assert [r["alpha"] for r in pq_rows] == [r["alpha"] for r in full]


def test_table_of_sweep_rows_reads_back_equal(tmp_path):
    rows = run_sweep(make_tasks(n_runs=2), tmp_path, progress=False)
    write_table(rows, tmp_path / "table.csv")
    assert read_table(tmp_path / "table.csv") == rows
    write_table([], tmp_path / "empty.csv")
    assert read_table(tmp_path / "empty.csv") == []


def test_progress_bar_counts_skipped_runs_as_done(tmp_path, capsys, monkeypatch):
    tasks = make_tasks(n_runs=2)
    run_sweep(tasks[:3], tmp_path, progress=False)
    assert capsys.readouterr().err == ""

    bars, seen = [], []
    real = driver._progress_bar

    def spy(enabled):
        bar = real(enabled)
        advance = bar.advance

        def recording_advance(task_id, advance_by=1):
            seen.append(bar.tasks[0].completed)
            advance(task_id, advance_by)

        bar.advance = recording_advance
        bars.append(bar)
        return bar

    monkeypatch.setattr(driver, "_progress_bar", spy)
    run_sweep(tasks, tmp_path, progress=True, description="demo runs")
    assert seen == list(range(3, len(tasks)))  # skipped runs count as done from the start
    (task,) = bars[0].tasks
    assert (task.description, task.total, task.completed) == ("demo runs", len(tasks), len(tasks))
    err = capsys.readouterr().err
    assert "demo runs" in err and f"{len(tasks)}/{len(tasks)}" in err


# ----------------------------------------------------------------------------- import paths
def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_old_import_path_warns_and_gives_the_same_objects():
    import importlib

    import lstdmu.experiments.sweep as new

    saved = sys.modules.pop("lstdmu.sweep", None)
    try:
        with pytest.warns(DeprecationWarning, match="sweep moved to lstdmu.experiments.sweep"):
            old = importlib.import_module("lstdmu.sweep")
        assert old is new
        assert old.run_sweep is new.run_sweep and old.Task is Task
        assert set(new.__all__) <= set(dir(old))
    finally:
        if saved is not None:
            sys.modules["lstdmu.sweep"] = saved
    # and in a fresh process, where the warning names the importing line
    err = subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c", "import lstdmu.sweep"],
        capture_output=True,
        text=True,
    ).stderr
    assert "DeprecationWarning: lstdmu.sweep moved to lstdmu.experiments.sweep" in err


def test_the_learn_lock_is_the_sweep_lock():
    from lstdmu import _lock

    assert sweep.folder_lock is _lock.folder_lock and sweep.LOCK_NAME == _lock.LOCK_NAME
    assert sweep.SweepWarning is _lock.SweepWarning


def test_importing_the_sweep_loads_no_experiment_and_no_environment():
    code = (
        "import sys, lstdmu.experiments.sweep\n"
        "print(' '.join(m for m in sys.modules if m.startswith('lstdmu.experiments.')\n"
        "               and not m.startswith('lstdmu.experiments.sweep')))\n"
        "heavy = ('gymnasium', 'scipy', 'pyarrow', 'rich', 'joblib', 'distributed')\n"
        "print(' '.join(m for m in heavy if m in sys.modules))"
    )
    experiments, heavy = _python(code).split("\n")[:2]
    assert experiments.split() == ["lstdmu.experiments.base", "lstdmu.experiments.configs"]
    assert heavy.split() == []


@pytest.mark.parametrize(
    "first",
    [
        "import lstdmu.experiments.pendulum",
        "import lstdmu.experiments.mountaincar",
        "from lstdmu.experiments import registered",
        "from lstdmu.experiments import MountainCar",
    ],
)
def test_built_in_experiments_register_in_table_order_whatever_is_imported_first(first):
    code = f"{first}\nfrom lstdmu.experiments import registered\nprint(*registered())"
    assert _python(code).split() == ["gridworld", "pendulum", "mountaincar"]
