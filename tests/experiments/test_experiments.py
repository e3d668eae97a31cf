"""The reproduction: small configs of every figure, determinism across backends, resume, CLI."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from benchmarks._common import ctrl_c_reaches_the_child
from typer.testing import CliRunner

import lstdmu
from lstdmu import experiments as ex
from lstdmu.cli import app
from lstdmu.experiments import sweep
from lstdmu.experiments.configs import GridWorldExperiment, PendulumExperiment, derive_seed
from lstdmu.experiments.gridworld import grid_run
from lstdmu.experiments.mountaincar import MountainCarExperiment
from lstdmu.experiments.report import claims
from lstdmu.experiments.reproduce import build_tasks, rebuild_report, reproduce
from lstdmu.experiments.sweep import read_table

ROOT = Path(__file__).resolve().parents[2]
ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)]),
    "MPLBACKEND": "Agg",
}

SMALL_GRID = GridWorldExperiment(
    expert_trajectories=(1, 10), runs=2, irl_max_iter=6, mc_rollouts=60, mc_walks=200
)
SMALL_PEND = PendulumExperiment(
    suboptimal_samples=(1, 200),
    runs=2,
    expert_episodes=300,
    mc_rollouts=60,
    true_rollouts=60,
    test_episodes=3,
    max_steps=300,
    n_start_states=20,
    runs_per_task=2,
)
SMALL_MCAR = MountainCarExperiment(
    expert_samples=(10,), runs=2, batch_episodes=200, irl_max_iter=3, eval_starts=3, max_steps=150
)


def _small(out, figures, **kw):
    return reproduce(
        figures,
        out,
        progress=False,
        grid=SMALL_GRID,
        pendulum=SMALL_PEND,
        configs={"mountaincar": SMALL_MCAR},
        **kw,
    )


def test_lstd_variant_improves_with_expert_samples():
    """Fig. 1 in small: 200 expert trajectories beat 10 (mean over runs of the best error)."""
    cfg = GridWorldExperiment(expert_trajectories=(10, 200))
    err = {}
    for x in (10, 200):
        vals = []
        for run in range(6):
            rows = grid_run(
                {"config": cfg.to_dict(), "variant": "lstd", "x": x, "run": run, "base_seed": 0},
                derive_seed(0, "t", x, run),
            )
            vals += [r["value"] for r in rows if r["metric"] == "best_true_error"]
        err[x] = float(np.mean(vals))
    assert err[200] < err[10]
    assert err[200] < 0.1


def test_config_round_trip_and_task_keys():
    cfg = PendulumExperiment(runs=3)
    assert PendulumExperiment.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(lstdmu.DataError, match="expected fields"):
        GridWorldExperiment.from_dict({"nonsense": 1})
    tasks = build_tasks(["fig1", "fig5", "fig3"], SMALL_GRID, SMALL_PEND, 0)
    keys = [t.key for t in tasks]
    assert len(keys) == len(set(keys))
    # fig1 and fig5 share the LSTD runs; fig3's pendulum runs are chunked by runs_per_task
    assert sum(k.startswith("grid/lstd/") for k in keys) == 2 * 2
    assert sum(k.startswith("pendulum/") for k in keys) == 3 * 2
    with pytest.raises(lstdmu.DataError, match="figures"):
        build_tasks(["fig9"], SMALL_GRID, SMALL_PEND, 0)


def test_reproduce_all_small_writes_everything(tmp_path):
    report = _small(tmp_path, ["all"])
    for f in ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6"):
        assert (tmp_path / f"{f}.png").stat().st_size > 1000
        assert (tmp_path / f"{f}.pdf").exists()
    rows = read_table(tmp_path / "results.csv")
    cols = list(rows[0])
    assert cols[:7] == ["figure", "variant", "x", "run", "seed", "metric", "value"]
    assert {r["figure"] for r in rows} == {"fig1", "fig2", "fig3", "fig4", "fig5", "fig6"}
    assert {r["variant"] for r in rows if r["figure"] == "fig3"} == {
        "lstd",
        "mc",
        "lstd_expert_only",
    }
    metrics = {r["metric"] for r in rows if r["figure"] == "fig1"}
    assert {
        "best_true_error",
        "best_iteration",
        "best_estimated_error",
        "expert_transitions",
    } <= metrics
    assert {"balancing_steps", "balancing_steps_by_estimate", "balancing_steps_first"} <= {
        r["metric"] for r in rows if r["figure"] == "fig3"
    }
    text = report.read_text()
    for cid in ("C1", "C2", "C3", "C4", "C5"):
        assert f"| {cid}:" in text
    meta = json.loads((tmp_path / "config.json").read_text())
    assert meta["gridworld"]["runs"] == 2 and "numpy" in meta["versions"]
    assert (tmp_path / "results.parquet").exists()


GRID_FIGS = ["fig1", "fig4", "fig5"]  # every GridWorld figure: tasks of both kinds


@pytest.fixture(scope="module")
def grid_folder(tmp_path_factory):
    """The GridWorld figures in small, serial: the reference the other backends, a resumed
    sweep and a rebuilt report are compared with (read only: copy it to change it)."""
    out = tmp_path_factory.mktemp("grid")
    _small(out, GRID_FIGS)
    return out


def test_same_table_serial_joblib_dask(tmp_path, grid_folder):
    # byte identity is a matter of task order and seeds, not of the model: the GridWorld
    # figures (point and fig4 tasks, several per worker) show it without the pendulum's cost
    distributed = pytest.importorskip("distributed")
    _small(tmp_path / "joblib", GRID_FIGS, jobs=2)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        _small(tmp_path / "dask", GRID_FIGS, scheduler=cluster.scheduler_address)
    assert len(list((grid_folder / "runs").rglob("*.json"))) > 2  # more than one per worker
    names = ["results.csv", "results.parquet", "report.md"]
    names += [f"{f}.{ext}" for f in GRID_FIGS for ext in ("png", "pdf")]
    for name in names:  # the table, the figures and the report: the same bytes
        ref = (grid_folder / name).read_bytes()
        assert (tmp_path / "joblib" / name).read_bytes() == ref, name
        assert (tmp_path / "dask" / name).read_bytes() == ref, name
    # the backend and the wall time are in config.json, not in the report
    meta = json.loads((tmp_path / "joblib" / "config.json").read_text())
    assert meta["jobs"] == 2 and meta["wall_time_s"] > 0
    assert "wall time " not in (grid_folder / "report.md").read_text()
    pdf = (grid_folder / "fig1.pdf").read_bytes()
    assert b"CreationDate" not in pdf


def test_killed_sweep_resumes_to_the_same_table(tmp_path, grid_folder):
    out = tmp_path / "killed"
    script = (
        "from tests.experiments.test_experiments import GRID_FIGS, _small; "
        f"_small({str(out)!r}, GRID_FIGS)"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], env=ENV)
    deadline = time.time() + 120
    while time.time() < deadline:
        done = list((out / "runs").rglob("*.json")) if (out / "runs").exists() else []
        if len(done) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "results.csv").exists(), "the sweep finished before it could be killed"
    for f in (out / "runs").rglob("*.json"):
        json.loads(f.read_text())  # every file present is complete
    with pytest.warns(sweep.SweepWarning, match="took over the stale lock"):
        _small(out, GRID_FIGS)
    assert (out / "results.csv").read_bytes() == (grid_folder / "results.csv").read_bytes()


def test_claims_verdicts_on_synthetic_rows():
    rows = []

    def add(fig, var, x, metric, values):
        for run, v in enumerate(values):
            rows.append(
                {
                    "figure": fig,
                    "variant": var,
                    "x": x,
                    "run": run,
                    "seed": 0,
                    "metric": metric,
                    "value": v,
                }
            )

    add("fig1", "lstd", 1, "best_true_error", [1.0, 1.2])
    add("fig1", "mc", 1, "best_true_error", [0.1, 0.1])
    add("fig1", "lstd", 200, "best_true_error", [0.02, 0.03])
    add("fig1", "mc", 200, "best_true_error", [0.07, 0.08])
    for x in (1, 200):
        add("fig1", "lstd", x, "best_iteration", [1, 1])
        add("fig1", "mc", x, "best_iteration", [12, 15])
    verdicts = {c["id"]: c["verdict"] for c in claims(rows)}
    assert verdicts == {"C1": "confirmed", "C2": "confirmed"}
    rows = [r for r in rows if not (r["variant"] == "mc" and r["metric"] == "best_iteration")]
    add("fig1", "mc", 1, "best_iteration", [1, 2])
    assert {c["id"]: c["verdict"] for c in claims(rows)}["C2"] == "partly confirmed"


# ---------------------------------------------------------------------- learn
runner = CliRunner()


def test_report_command_rebuilds_from_the_table(tmp_path, grid_folder):
    import shutil

    shutil.copytree(grid_folder, tmp_path, dirs_exist_ok=True)
    for f in tmp_path.glob("fig*.png"):
        f.unlink()
    (tmp_path / "report.md").unlink()
    res = runner.invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "report.md").exists() and (tmp_path / "fig4.png").exists()
    for name in ["report.md", *(f"{f}.png" for f in GRID_FIGS)]:  # what reproduce wrote
        assert (tmp_path / name).read_bytes() == (grid_folder / name).read_bytes(), name
    res = runner.invoke(app, ["report", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "results.csv" in res.output


# ---------------------------------------------------------------- the committed reproduction
def test_committed_reproduction_is_reproduced_value_for_value():
    """A few tasks of docs/reproduction (100 runs), rerun, give its values within the
    stated tolerance (another CPU's BLAS kernels round differently)."""
    from benchmarks.check_reproduction import check

    out = check(sample=4)
    assert out.n_tasks >= 5 and out.n_rows > 200
    assert out.differences == []


@pytest.mark.parametrize("exact", [False, True])
def test_check_reproduction_finds_a_changed_value(tmp_path, exact):
    import pyarrow as pa
    import pyarrow.parquet as pq
    from benchmarks.check_reproduction import REFERENCE, TOLERANCE, check

    table = pq.read_table(REFERENCE / "results.parquet")
    values = table.column("value").to_pylist()
    row = table.slice(0, 1).to_pylist()[0]
    old = values[0]
    values[0] = old * (1 + 1e-6) + 1e-8  # a real change, far outside the tolerance
    allowed = max(TOLERANCE.rel * abs(old), TOLERANCE.abs)
    assert abs(values[0] - old) > 100 * allowed
    table = table.set_column(table.column_names.index("value"), "value", pa.array(values))
    pq.write_table(table, tmp_path / "results.parquet")
    (tmp_path / "config.json").write_bytes((REFERENCE / "config.json").read_bytes())
    out = check(tmp_path, keys=["grid/lstd/x=1/run=000"], exact=exact)
    changed = [d for d in out.differences if f"'metric': '{row['metric']}'" in d]
    assert len(changed) == 1 and not out.ok
    if not exact:  # bit for bit, another CPU's last bits differ too
        assert out.differences == changed


def test_check_reproduction_tolerance_and_exact_comparison():
    """Within the tolerance: agreed (bit for bit only with tolerance None); outside: a
    difference; NaN only with NaN; ints, strings and types exactly."""
    from benchmarks.check_reproduction import TOLERANCE, Outcome, compare

    base = {"figure": "f", "variant": "v", "x": 1, "run": 0, "metric": "m", "seed": 7}
    ref = [base | {"value": 0.37024106564971765}, base | {"metric": "z", "value": 0.0}]

    def diffs(value, zero=0.0, tolerance=TOLERANCE, **other):
        rows = [base | {"value": value} | other, base | {"metric": "z", "value": zero}]
        return compare(rows, ref, tolerance)

    near = 0.37024106564971776  # another CPU's last bits
    assert diffs(near) == [] and diffs(0.3702410656497 * (1 + TOLERANCE.rel / 10)) == []
    assert diffs(near, zero=TOLERANCE.abs / 10) == []
    assert len(diffs(near, tolerance=None)) == 1  # bit for bit
    assert diffs(0.37024106564971765, tolerance=None) == []
    assert len(diffs(0.3702410656497 * (1 + 10 * TOLERANCE.rel))) == 1
    assert len(diffs(near, zero=10 * TOLERANCE.abs)) == 1
    assert len(diffs(float("nan"))) == 1 and len(diffs(near, seed=8)) == 1
    assert len(diffs(near, zero=0)) == 1  # an int where a float was: exactly, with its type
    outcome = Outcome(n_tasks=1, n_rows=2)
    compare([base | {"value": near}], ref, TOLERANCE, outcome)
    assert outcome.n_inexact == 1 and 0 < outcome.max_rel < 1e-15 and outcome.used < 1e-6


def _blas_kernel(env: dict[str, str]) -> str | None:
    """The OpenBLAS kernel a fresh Python process runs with ``env`` (None: no OpenBLAS)."""
    code = (
        "import numpy, threadpoolctl\n"
        "k = [i for i in threadpoolctl.threadpool_info() if i.get('internal_api') == 'openblas']\n"
        "print(k[0].get('architecture') if k else '')"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    return out.stdout.strip() or None


def test_committed_reproduction_holds_with_another_blas_kernel():
    """The committed table checked in a process running another OpenBLAS kernel family
    (``OPENBLAS_CORETYPE``), as on another CPU: within the tolerance."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    env.pop("OPENBLAS_CORETYPE", None)
    own = _blas_kernel(env)
    if own is None:
        pytest.skip("numpy does not run on OpenBLAS here: OPENBLAS_CORETYPE has no effect")
    other = "Sandybridge" if own == "Haswell" else "Haswell"
    env["OPENBLAS_CORETYPE"] = other
    if _blas_kernel(env) != other:
        pytest.skip(f"this OpenBLAS ({own}) does not switch to {other} with OPENBLAS_CORETYPE")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), str(ROOT)])
    code = (
        "import json, warnings\n"
        "warnings.simplefilter('ignore')\n"
        "from benchmarks.check_reproduction import check\n"
        "out = check(keys=['grid/lstd/x=100/run=051', 'grid-fig4/mc/run=000'])\n"
        "print(json.dumps([out.n_rows, out.differences, out.n_inexact, out.used]))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr[-2000:]
    n_rows, differences, n_inexact, used = json.loads(res.stdout.strip().splitlines()[-1])
    assert n_rows > 60 and differences == [], (other, differences)
    assert used < 1, (other, n_inexact, used)


# ---------------------------------------------------------------- the registry
def test_registry_lists_the_figures_and_their_experiments():
    assert ex.figures() == ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6")
    assert list(ex.registered()) == ["gridworld", "pendulum", "mountaincar"]
    assert ex.experiment_of("fig3").name == "pendulum"
    with pytest.raises(lstdmu.DataError, match="expected among"):
        ex.experiment_of("fig9")
    with pytest.raises(lstdmu.DataError, match="already drawn by 'gridworld'"):

        @ex.register
        class Clash(ex.Experiment):
            name, figures, config_type = "clash", ("fig1",), GridWorldExperiment

            def tasks(self, figures, config, seed):
                return []

            def plot(self, figure, summary, out, config):
                return []


@dataclasses.dataclass(frozen=True)
class DemoConfig(ex.ExperimentConfig):
    runs: int = 3
    n: int = 8
    share: float = dataclasses.field(default=0.5, metadata={"report": True})


def _demo_claim(s, cfg):
    if not s.has("figdemo"):
        return None
    norms = s.get("figdemo", "demo", "norm", 0)
    parts = {f"norm below 1 in at least {cfg.share:.0%} of runs": np.mean(norms < 1) >= cfg.share}
    return ex.Claim("C9", "demo norms are small", ex.report.verdict(parts), "n/a", "figdemo")


class DemoExperiment(ex.Experiment):
    """A whole experiment in a few lines: its tasks, its figure and its claim."""

    name, figures, config_type = "demo", ("figdemo",), DemoConfig
    claims = (_demo_claim,)
    notes = {"figdemo": "The demo task's norms."}

    def tasks(self, figures, config, seed):
        return [
            sweep.Task(
                f"demo/run={r:03d}",
                "lstdmu.experiments.sweep.demo:demo_task",
                {"figure": "figdemo", "run": r, "n": config.n},
                derive_seed(seed, "demo", r),
            )
            for r in range(config.runs)
        ]

    def plot(self, figure, summary, out, config):
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots()
        ax.plot(summary.get(figure, "demo", "norm", 0))
        return ex.report.save_figure(fig, out, figure)


@pytest.fixture
def demo_experiment():
    from lstdmu.experiments import base

    ex.register(DemoExperiment())
    try:
        yield
    finally:
        base._REGISTRY.pop("demo")


def test_a_registered_experiment_runs_through_reproduce_report_and_cli(tmp_path, demo_experiment):
    assert "figdemo" in ex.figures()
    report = reproduce(["figdemo"], tmp_path, progress=False, configs={"demo": DemoConfig(runs=2)})
    assert {r["run"] for r in read_table(tmp_path / "results.csv")} == {0, 1}
    text = report.read_text()
    assert "| C9: demo norms are small |" in text and "The demo task's norms." in text
    assert (tmp_path / "figdemo.png").exists()
    assert json.loads((tmp_path / "config.json").read_text())["demo"]["share"] == 0.5
    # a report-only threshold is not a setting of the runs: no new sweep for another share
    assert "share" not in DemoExperiment().tasks(["figdemo"], DemoConfig(), 0)[0].params
    cfg = json.loads((tmp_path / "config.json").read_text())
    cfg["demo"]["share"] = 1.01
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    assert "**refuted**" in rebuild_report(tmp_path).read_text()


def test_claim_thresholds_come_from_the_configs():
    rows = _claim_rows()
    strict = {"gridworld": GridWorldExperiment(c2_first_share=1.0, c2_mc_median=20)}
    loose = {c["id"]: c for c in claims(rows)}
    tight = {c["id"]: c for c in claims(rows, strict)}
    assert loose["C2"]["verdict"] == "confirmed"
    assert tight["C2"]["verdict"] == "partly confirmed"
    assert "(>= 100% of runs)" in tight["C2"]["numbers"]
    assert "median >= 20" in tight["C2"]["numbers"]
    for name, field in (("gridworld", "c1_same_share"), ("pendulum", "success_steps")):
        cfg = ex.registered()[name].config_type()
        assert field in cfg.to_dict() and field not in cfg.task_dict()


def _claim_rows():
    rows = []
    for x, lstd, mc in ((1, [1.0, 1.2], [0.1, 0.1]), (200, [0.02, 0.03], [0.07, 0.08])):
        for var, vals, its in (("lstd", lstd, [1, 1]), ("mc", mc, [12, 15])):
            for run, (v, it) in enumerate(zip(vals, its, strict=True)):
                base = {"figure": "fig1", "variant": var, "x": x, "run": run, "seed": 0}
                rows.append(base | {"metric": "best_true_error", "value": v})
                rows.append(base | {"metric": "best_iteration", "value": it})
    return rows


def test_pendulum_basis_is_defined_once():
    phi, sa = ex.pendulum_features()
    assert phi.n_features == 10 and sa.n_features == 30
    assert ex.pendulum_features() is ex.pendulum_features()
    from benchmarks import _common

    assert _common.pendulum_features is ex.pendulum_features


# ---------------------------------------------------------------- atomic files
KILL_MID_WRITE = """
import json, os, signal, sys
from pathlib import Path
import lstdmu._atomic as atomic
import matplotlib.pyplot, pyarrow.parquet  # imported once, before the forks
from tests.experiments.test_experiments import _small
real_fsync = os.fsync

def write_killed(out, target):  # SIGKILL halfway through writing target
    def fsync(fd):
        name = os.readlink(f"/proc/self/fd/{fd}") if os.path.exists(f"/proc/self/fd/{fd}") else ""
        if Path(name).name.startswith("." + target + "."):
            os.ftruncate(fd, os.fstat(fd).st_size // 2)  # half written
            os.kill(os.getpid(), signal.SIGKILL)
        real_fsync(fd)

    atomic.os.fsync = fsync
    _small(out, ["fig4"])

status = {}
for out, target in json.loads(sys.argv[1]):  # one forked writer per target
    pid = os.fork()
    if pid == 0:
        try:
            write_killed(out, target)
        finally:
            os._exit(70)  # not killed: the test sees this code
    code = os.waitpid(pid, 0)[1]
    status[target] = -os.WTERMSIG(code) if os.WIFSIGNALED(code) else os.WEXITSTATUS(code)
print(json.dumps(status))
"""

WRITTEN = ["results.csv", "results.parquet", "config.json", "fig4.png", "fig4.pdf", "report.md"]


@pytest.fixture(scope="module")
def fig4_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig4")
    _small(out, ["fig4"])
    return out


@pytest.fixture(scope="module")
def killed_writers(fig4_folder, tmp_path_factory):
    """A copy of ``fig4_folder`` per file, its writer killed mid-write: one subprocess forks
    one writer per file (a process's start-up is most of a writer's time)."""
    import shutil

    outs, before = {}, {}
    for target in WRITTEN:
        outs[target] = tmp_path_factory.mktemp("killed") / "out"
        shutil.copytree(fig4_folder, outs[target])
        before[target] = (outs[target] / target).read_bytes()
    jobs = json.dumps([[str(outs[t]), t] for t in WRITTEN])
    proc = subprocess.run(
        [sys.executable, "-c", KILL_MID_WRITE, jobs], env=ENV, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    status = json.loads(proc.stdout.splitlines()[-1])
    return {t: (outs[t], before[t], status[t], proc.stderr) for t in WRITTEN}


@pytest.mark.skipif(
    not (Path("/proc/self/fd").exists() and hasattr(os, "fork")), reason="needs /proc, fork"
)
@pytest.mark.parametrize("target", WRITTEN)
def test_a_writer_killed_mid_write_leaves_the_old_file_intact(killed_writers, target):
    out, before, status, stderr = killed_writers[target]
    assert status == -signal.SIGKILL, stderr[-2000:]
    assert (out / target).read_bytes() == before  # the old file, whole
    assert list(out.glob(f".{target}.*.tmp"))  # the killed write's partial temporary file
    with pytest.warns(sweep.SweepWarning, match="took over the stale lock"):
        _small(out, ["fig4"])  # and the next run is fine
    if target == "config.json":  # the one file that records the wall time
        new, old = json.loads((out / target).read_text()), json.loads(before)
        assert new.pop("wall_time_s") > 0 and old.pop("wall_time_s") > 0
        assert new == old
    else:
        assert (out / target).read_bytes() == before


@pytest.mark.parametrize("target", WRITTEN)
def test_a_failing_writer_leaves_the_old_file_intact(fig4_folder, tmp_path, monkeypatch, target):
    import shutil

    import lstdmu._atomic as atomic

    out = tmp_path / "out"
    shutil.copytree(fig4_folder, out)
    before = (out / target).read_bytes()
    real = os.replace

    def failing(src, dst):
        if Path(dst).name == target:
            raise OSError(28, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", failing)
    with pytest.raises(OSError, match="No space left"):
        _small(out, ["fig4"])
    monkeypatch.undo()
    assert (out / target).read_bytes() == before
    assert not list(out.glob(".*.tmp"))  # the failed write cleaned up after itself
    assert not (out / sweep.LOCK_NAME).exists()  # and the lock was released


# ---------------------------------------------------------------- the command line
def _cli(args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "lstdmu.cli", *args], env=ENV, capture_output=True, text=True, **kw
    )


@pytest.fixture(scope="module")
def a_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("f") / "file.txt"
    path.write_text("x")
    return path


BAD = [
    (["reproduce", "fig1", "--out", "{file}"], "expected a folder, got the file"),
    (["reproduce", "fig1", "--out", "{file}/sub"], "expected a folder, got the file"),
    (["reproduce", "fig1", "--seed", "-1", "--out", "{tmp}/o"], "--seed: expected a non-negative"),
    (["reproduce", "fig9", "--out", "{tmp}/o"], "FIGURES: expected among fig1"),
    (["reproduce", "fig1", "all", "figX", "--out", "{tmp}/o"], "got figX"),
    (["reproduce", "fig1", "--runs", "0", "--out", "{tmp}/o"], "--runs: expected a positive"),
    (["reproduce", "fig1", "--runs", "-3", "--out", "{tmp}/o"], "--runs: expected a positive"),
    (["reproduce", "fig1", "--jobs", "0", "--out", "{tmp}/o"], "--jobs: expected a non-zero"),
    (["reproduce", "fig4", "--scheduler", "", "--out", "{tmp}/o"], "--scheduler: expected"),
    (
        ["reproduce", "fig4", "--scheduler", "tcp://127.0.0.1:1", "--out", "{tmp}/o"],
        "could not connect to 'tcp://127.0.0.1:1'",
    ),
    (["report", "{file}"], "expected the folder written by lstdmu reproduce"),
    (["report", "{tmp}/nothing"], "results.csv: expected the output of lstdmu reproduce"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[" ".join(a[:3]) for a, _ in BAD])
def test_bad_invocations_are_one_error_line(tmp_path, a_file, args, message):
    args = [a.format(file=a_file, tmp=tmp_path) for a in args]
    start = time.monotonic()
    res = _cli(args, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert message in lines[0]
    assert not (tmp_path / "o" / "runs").exists()  # checked before any work
    if "--scheduler" in args:
        assert time.monotonic() - start < 60


def test_reproduce_into_a_read_only_folder_is_an_error_line(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    tmp_path.chmod(0o500)
    try:
        res = _cli(["reproduce", "fig4", "--out", str(tmp_path / "o")])
    finally:
        tmp_path.chmod(0o700)
    assert res.returncode == 2 and "not writable" in res.stderr
    assert "Traceback" not in res.stderr


def test_report_of_a_malformed_config_is_an_error_line(fig4_folder, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(fig4_folder, out)
    (out / "config.json").write_text("{not json")
    res = _cli(["report", str(out)])
    assert res.returncode == 2 and "config.json: expected the JSON" in res.stderr
    assert "Traceback" not in res.stderr


def test_malformed_run_files_are_recomputed_with_a_message(fig4_folder, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(fig4_folder, out)
    (run,) = (out / "runs").rglob("*.json")
    table = (out / "results.csv").read_bytes()
    record = json.loads(run.read_text())
    record["rows"] = "abc"
    run.write_text(json.dumps(record))
    messages = []
    _small(out, ["fig4"], notify=messages.append)
    assert len(messages) == 1 and "digest" in messages[0] and run.name in messages[0]
    assert (out / "results.csv").read_bytes() == table
    run.unlink()
    run.mkdir()  # a directory in place of the run file
    _small(out, ["fig4"], notify=messages.append)
    assert "a directory where a run file should be" in messages[-1]
    assert (out / "results.csv").read_bytes() == table


HOLD = """
import sys, time
from lstdmu.experiments import reproduce as r
real = r.run_sweep
def slow(*a, **k):
    print("sweeping", flush=True)
    time.sleep(60)
r.run_sweep = slow
from tests.experiments.test_experiments import _small
_small(sys.argv[1], ["fig4"], seed=7)
"""


def test_two_reproduce_on_one_folder_one_refuses(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)], env=ENV, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "sweeping"
        res = _cli(["reproduce", "fig4", "--seed", "1", "--out", str(out)])
        assert res.returncode == 2, res.stderr
        assert f"held by process {proc.pid}" in res.stderr and '"seed": 7' in res.stderr
        assert "Traceback" not in res.stderr
        assert not (out / "runs").exists()
    finally:
        proc.kill()
        proc.wait()
    # the holder is dead: its stale lock is taken over, with a message
    messages = []
    _small(out, ["fig4"], notify=messages.append)
    assert any(f"stale lock of process {proc.pid}" in m for m in messages)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_reproduce_stops_its_workers_and_says_how_to_resume(tmp_path, sig, code):
    import psutil

    out = tmp_path / "out"
    args = ["reproduce", "fig1", "--runs", "20", "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "lstdmu.cli", *args, "--no-progress"],
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=ctrl_c_reaches_the_child,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list(out.rglob("*.json"))) < 2:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        workers = psutil.Process(proc.pid).children(recursive=True)
        assert workers
        proc.send_signal(sig)
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert "Run the same command again to resume: lstdmu reproduce fig1" in err
    assert "leaked" not in err and "Traceback" not in err
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, alive
    assert not (out / sweep.LOCK_NAME).exists()
