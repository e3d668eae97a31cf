"""Clean errors on the command line: one ``error:`` line and exit code 2 for a user's
mistake (issue 16, items 9-12), messages printed literally, workers' warnings shown by
the caller, a lost Dask worker reported with advice, loky workers that do not outlive a
killed ``reproduce``, and a subset of ``benchmarks/bad_invocations.py``."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu import DataError
from lstdmu import io as lio
from lstdmu.cli import app
from lstdmu.errors import LstdmuWarning
from lstdmu.experiments.sweep import Task, read_table, run_sweep
from lstdmu.features.spec import parse_features

runner = CliRunner()
GRID = "lstdmu/GridWorld-v0"
ROOT = Path(__file__).resolve().parents[2]
# child processes run the lstdmu under test (this worktree's, or an installed one)
PATH = f"{Path(lstdmu.__file__).resolve().parents[1]}{os.pathsep}{ROOT}"


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def assert_clean_error(res, *words: str) -> None:
    """Exit 2, no traceback, one ``error:`` line holding every word."""
    out = res.output if hasattr(res, "output") else res.stdout + res.stderr
    code = res.exit_code if hasattr(res, "exit_code") else res.returncode
    assert code == 2, out
    assert "Traceback" not in out, out
    if hasattr(res, "exception"):
        assert res.exception is None or isinstance(res.exception, SystemExit), out
    errors = [line for line in out.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, out
    for w in words:
        assert w in errors[0], out


def cli(*args: object, fsize: int | None = None, timeout: float = 120, **kw):
    """``lstdmu ARGS`` in a child process (through the console entry point's handler)."""

    def limit() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    env = os.environ | {"PYTHONPATH": PATH, "CI": "1"}
    code = "import sys; from lstdmu.cli import main; sys.argv[0] = 'lstdmu'; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        preexec_fn=limit if fsize is not None else None,
        **kw,
    )


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    grid = lstdmu.collect(GRID, "random", n_episodes=5, seed=0)
    pend = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_transitions=60, seed=0)
    return {
        "grid": lio.save(grid, folder / "grid.npz"),
        "pendulum": lio.save(pend, folder / "pendulum.npz"),
    }


# ------------------------------------------------------------------ item 9
def test_an_environment_whose_module_does_not_import(tmp_path):
    res = invoke("collect", "nosuchmod:Env-v0", "--out", tmp_path / "a.npz")
    assert_clean_error(res, "ENV_ID", "nosuchmod:Env-v0", "does not import")
    res = invoke("evaluate", "random", "nosuchmod:Env-v0")
    assert_clean_error(res, "ENV", "nosuchmod:Env-v0")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_an_output_folder_that_refuses_files_is_refused_before_work():
    res = invoke("collect", GRID, "--episodes", 1, "--out", "/proc/x.npz")
    assert_clean_error(res, "--out", "expected a writable folder", "/proc")
    res = invoke("convert", "x.npz", "/proc/x.parquet")  # input checked first
    assert res.exit_code == 2 and "Traceback" not in res.output


def test_a_malformed_or_existing_minari_id_is_refused_before_work(tmp_path, monkeypatch):
    pytest.importorskip("minari")
    res = invoke("collect", GRID, "--episodes", 1, "--out", "minari:bad id")
    assert_clean_error(res, "--out", "minari:bad id", "NAME-vN")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    (tmp_path / "grid" / "there-v0").mkdir(parents=True)
    res = invoke("collect", GRID, "--episodes", 1, "--out", "minari:grid/there-v0")
    assert_clean_error(res, "--out", "exists")


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_the_file_size_limit_is_one_error_line_naming_the_file(tmp_path, suffix):
    out = tmp_path / f"big{suffix}"
    res = cli("collect", GRID, "--transitions", 3000, "--out", out, fsize=2048)
    assert_clean_error(res, str(out), "File too large", "ulimit -f")


def test_learn_at_the_file_size_limit_has_no_empty_file_name(files, tmp_path):
    res = cli("learn", files["grid"], "--out", tmp_path / "l", "--no-progress", fsize=2048)
    assert_clean_error(res, "File too large")
    assert "error: :" not in res.stderr


@pytest.mark.parametrize("spec", ["os:system", "numpy:zeros", "numpy:ones"])
def test_a_callable_that_is_no_feature_map(files, tmp_path, spec):
    res = invoke("learn", files["pendulum"], "--features", spec, "--out", tmp_path / "o")
    assert_clean_error(res, f"--features {spec!r}", "expected a feature map")
    obs = np.zeros((4, 2))
    with pytest.raises(DataError, match="fails on observations of shape"):
        parse_features(spec, obs)


def test_a_results_table_of_random_bytes(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "results.csv").write_bytes(np.random.default_rng(0).bytes(3000))
    res = invoke("report", tmp_path)
    assert_clean_error(res, "results.csv", "UTF-8")
    with pytest.raises(DataError, match="expected a UTF-8 CSV"):
        read_table(tmp_path / "results.csv")


def test_evaluate_refuses_more_episodes_than_its_maximum():
    MAX_EPISODES = 10_000  # noqa: N806  (lstdmu.cli.evaluate.MAX_EPISODES)

    res = invoke("evaluate", "random", GRID, "--episodes", 10**12)
    assert_clean_error(res, "--episodes", f"at most {MAX_EPISODES}", str(10**12))
    assert str(MAX_EPISODES) in invoke("evaluate", "--help").output


def test_the_entry_point_reports_lstdmu_and_os_errors_in_one_line(monkeypatch, capsys):
    import lstdmu.cli as cli_module

    for exc, words in [
        (DataError("x: expected a, got b"), "x: expected a, got b"),
        (OSError(errno.EFBIG, "File too large"), "ulimit -f"),
    ]:

        def boom(exc=exc):
            raise exc

        monkeypatch.setattr(cli_module, "app", boom)
        with pytest.raises(SystemExit) as done:
            cli_module.main()
        assert done.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and words in err and err.count("\n") == 1
    monkeypatch.setattr(cli_module, "app", lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):  # a bug keeps its traceback
        cli_module.main()


# ------------------------------------------------------------------ item 10
def test_bracketed_text_in_messages_prints_literally(files, tmp_path):
    res = invoke("learn", files["pendulum"], "--features", "rbf:2:nan,0,0,1", "--out", tmp_path)
    assert_clean_error(res, "low=[nan, 0.0]", "high=[0.0, 1.0]")


def test_os_errors_name_their_file():
    from lstdmu.cli._common import describe_os_error

    assert describe_os_error(OSError(errno.EFBIG, "File too large"), "f.npz") == (
        "f.npz: File too large (the file size limit, ulimit -f, is reached)"
    )
    err = FileNotFoundError(errno.ENOENT, "No such file or directory", "/a/b")
    assert describe_os_error(err, "ignored") == "/a/b: No such file or directory"
    assert describe_os_error(OSError("plain")) == "plain"


def test_a_workers_warnings_are_shown_by_the_caller(tmp_path):
    message = "low=[nan, 0.0]: read with care"
    tasks = [
        Task(
            key=f"w/{i}",
            fn="lstdmu.experiments.sweep.demo:demo_task",
            params={"n": 4, "warn": message},
            seed=i,
        )
        for i in range(4)
    ]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_sweep(tasks, tmp_path / "sweep", jobs=2, progress=False)
    shown = [w for w in caught if issubclass(w.category, LstdmuWarning)]
    assert shown and all(str(w.message) == message for w in shown)


def test_a_workers_warning_on_the_command_line_is_one_warning_line(tmp_path):
    code = (
        "import warnings; from lstdmu.cli._common import print_warnings; print_warnings()\n"
        "from lstdmu.experiments.sweep import Task, run_sweep\n"
        "t = [Task(key=f'w/{i}', fn='lstdmu.experiments.sweep.demo:demo_task',\n"
        "          params={'n': 4, 'warn': "
        f"'low=[nan, 0.0]'}}, seed=i) for i in range(4)]\n"
        f"run_sweep(t, {str(tmp_path / 's')!r}, jobs=2, progress=False)\n"
    )
    env = os.environ | {"PYTHONPATH": PATH}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    assert res.returncode == 0, res.stderr
    assert res.stderr.splitlines() == ["warning: low=[nan, 0.0]"], res.stderr


# ------------------------------------------------------------------ item 11
class _CommClosed:
    """A client whose connection to a worker closes: distributed's own exception."""

    def __init__(self, method: str) -> None:
        self.method = method

    def _closed(self, *args, **kwargs):
        from distributed.comm.core import CommClosedError

        raise CommClosedError("in <TCP (closed) ConnectionPool.scatter local=tcp://x>")

    def __getattr__(self, name: str):
        if name == self.method:
            return self._closed
        raise AttributeError(name)


def test_a_connection_closed_during_scatter_is_a_worker_lost_error():
    pytest.importorskip("distributed")
    from lstdmu.td.distributed import WorkerLostError, _futures, _sum

    data = lstdmu.collect(GRID, "random", n_episodes=2, seed=0)
    with pytest.raises(WorkerLostError, match="scattered.*file paths or dask.delayed"):
        _futures(_CommClosed("scatter"), [data])
    with pytest.raises(WorkerLostError, match="CommClosedError"):
        _sum(_CommClosed("gather"), [])
    with pytest.raises(AttributeError):  # anything else is not a lost worker
        _futures(_CommClosed("gather"), [data])


@pytest.mark.slow
def test_a_sweep_task_that_kills_its_dask_worker_is_a_worker_lost_error(tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    from lstdmu.td.distributed import WorkerLostError

    tasks = [
        Task(key="k/0", fn="lstdmu.experiments.sweep.demo:demo_task", params={"exit": True}, seed=0)
    ]
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.CRITICAL,
    ) as cluster:
        with distributed.Client(cluster) as client:
            before = set(client.scheduler_info()["workers"])
            with pytest.raises(WorkerLostError, match="k/0.*run the same sweep again"):
                run_sweep(tasks, tmp_path, scheduler=cluster.scheduler_address, progress=False)
            # the nanny restarts the killed worker; closing the cluster in the middle of
            # that restart fails inside distributed ("can only join a started process")
            deadline = time.monotonic() + 120
            while not set(client.scheduler_info()["workers"]) - before:
                assert time.monotonic() < deadline, "the killed worker was not restarted"
                time.sleep(0.1)


# ------------------------------------------------------------------ item 12
def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _cmdline(pid: int) -> bytes:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes()
    except OSError:
        return b""


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_killed_reproduce_leaves_no_workers(tmp_path):
    env = os.environ | {"PYTHONPATH": PATH, "MPLBACKEND": "Agg"}
    args = ["reproduce", "fig1", "--runs", "4", "--jobs", "2", "--no-progress"]
    code = "import sys; from lstdmu.cli import main; sys.argv[0] = 'lstdmu'; main()"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *args, "--out", str(tmp_path)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if sum(b"LokyProcess" in _cmdline(k) for k in _children(proc.pid)) >= 2:
                break
            time.sleep(0.1)
        assert proc.poll() is None, "reproduce ended before its workers could be seen"
        kids = _children(proc.pid)  # workers and resource trackers
        assert len(kids) >= 3, kids
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.monotonic() + 60  # generous: loky's own idle timeout is 300 s
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.2)
    left = [k for k in kids if _alive(k)]
    for k in left:  # do not leave them behind when the test fails
        os.kill(k, signal.SIGKILL)
    assert not left


# ------------------------------------------------------- the benchmark's cases
SUBSET = (
    "collect nosuchmod:Env-v0",
    "learn pendulum.npz --features numpy:zeros",
    "evaluate random lstdmu/GridWorld-v0 --episodes 1000000000000",
    "report rep_random_csv",
    "info garbage.npz",
    "reproduce fig1 --out /proc/r",
)


def test_a_subset_of_the_bad_invocations_benchmark_is_clean(tmp_path):
    from benchmarks.bad_invocations import cases, run_case, write_files

    chosen = [c for c in cases() if any(str(c).startswith(f"lstdmu {s}") for s in SUBSET)]
    assert len(chosen) == len(SUBSET)
    write_files(tmp_path)
    outcomes = [run_case(c, tmp_path) for c in chosen]
    assert [o.kind for o in outcomes] == ["clean"] * len(chosen), [
        (str(o.case), o.last) for o in outcomes if o.kind != "clean"
    ]


def test_warnings_are_shown_once_per_kind_and_counted(tmp_path):
    """The CLI's warning display: the first of each kind in full, the rest counted in one
    line at exit (``make run`` once printed 177 lines of one warning)."""
    script = """
import warnings
from lstdmu.cli._common import print_warnings, summarise_warnings
from lstdmu.errors import LstdmuWarning

class OtherWarning(LstdmuWarning):
    pass

print_warnings()
for i in range(5):
    warnings.warn(f"component {i} [0, 1] out of range", LstdmuWarning)
warnings.warn("another kind", OtherWarning)
summarise_warnings()
print_warnings()  # the next command (CliRunner: the same process) starts afresh
warnings.warn("component 9 [0, 1] out of range", LstdmuWarning)
"""
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [
        "warning: component 0 [0, 1] out of range",
        "warning: another kind",
        "warning: 4 more LstdmuWarning like the one above (shown once per kind)",
        "warning: component 9 [0, 1] out of range",
    ]
