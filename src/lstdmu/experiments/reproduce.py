"""The reproduction driver: tasks per figure, the sweep, the table, figures and report."""

from __future__ import annotations

import json
import platform
import time
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Any

from ..errors import DataError
from ..sweep import Task, run_sweep, write_table
from .configs import GridWorldExperiment, PendulumExperiment, derive_seed
from .report import plot_all, write_report

__all__ = ["FIGURES", "build_tasks", "rebuild_report", "reproduce"]

FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5")
GRID_FN = "lstdmu.experiments.gridworld:grid_run"
PENDULUM_FN = "lstdmu.experiments.pendulum:pendulum_run"


def build_tasks(
    figures: list[str], grid: GridWorldExperiment, pendulum: PendulumExperiment, seed: int
) -> list[Task]:
    """The runs the figures need; figures that share runs (1 and 5, 2 and 3) share tasks."""
    unknown = set(figures) - set(FIGURES)
    if unknown:
        raise DataError(f"figures: expected among {FIGURES}, got {sorted(unknown)}")
    tasks: dict[str, Task] = {}
    gcfg, pcfg = grid.to_dict(), pendulum.to_dict()

    def add(key: str, fn: str, params: dict[str, Any], task_seed: int) -> None:
        tasks.setdefault(key, Task(key=key, fn=fn, params=params, seed=task_seed))

    grid_variants = (["lstd", "mc"] if "fig1" in figures else []) + (
        ["lstd"] if "fig5" in figures else []
    )
    for variant in dict.fromkeys(grid_variants):
        for x in grid.expert_trajectories:
            for run in range(grid.runs):
                add(
                    f"grid/{variant}/x={x}/run={run:03d}",
                    GRID_FN,
                    {"config": gcfg, "variant": variant, "x": x, "run": run, "base_seed": seed},
                    derive_seed(seed, "grid", variant, x, run),
                )
    if "fig4" in figures:
        run, x = grid.fig4_seed_run, max(grid.expert_trajectories)
        add(
            f"grid-fig4/mc/run={run:03d}",
            GRID_FN,
            {
                "config": gcfg,
                "variant": "mc",
                "x": x,
                "run": run,
                "base_seed": seed,
                "kind": "fig4",
            },
            derive_seed(seed, "grid-fig4", run),
        )
    n_runs = pendulum.runs if "fig3" in figures else 1 if "fig2" in figures else 0
    size = max(1, int(pendulum.runs_per_task))
    for variant in ("lstd", "mc", "lstd_expert_only"):
        for x in pendulum.suboptimal_samples:
            for lo in range(0, n_runs, size):
                runs = list(range(lo, min(lo + size, n_runs)))
                add(
                    f"pendulum/{variant}/x={x}/runs={runs[0]:03d}-{runs[-1]:03d}",
                    PENDULUM_FN,
                    {"config": pcfg, "variant": variant, "x": x, "runs": runs, "base_seed": seed},
                    derive_seed(seed, "pendulum-task", variant, x, lo, len(runs)),
                )
    return list(tasks.values())


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in (
        "lstd-mu",
        "numpy",
        "scipy",
        "gymnasium",
        "cvxpy",
        "clarabel",
        "matplotlib",
        "joblib",
        "distributed",
    ):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def reproduce(
    figures: list[str],
    out_dir: str | Path,
    *,
    runs: int | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
    seed: int = 0,
    progress: bool = True,
    grid: GridWorldExperiment | None = None,
    pendulum: PendulumExperiment | None = None,
) -> Path:
    """Run (or resume) the sweep for ``figures`` and write the table, figures and report.

    ``runs`` overrides both configs' number of runs per point. Returns the report's path.
    """
    figures = list(FIGURES) if figures == ["all"] else list(dict.fromkeys(figures))
    grid = grid or GridWorldExperiment()
    pendulum = pendulum or PendulumExperiment()
    if runs is not None:
        if int(runs) < 1:
            raise DataError(f"runs: expected a positive integer, got {runs}")
        grid, pendulum = replace(grid, runs=int(runs)), replace(pendulum, runs=int(runs))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = build_tasks(figures, grid, pendulum, seed)
    start = time.perf_counter()
    rows = run_sweep(
        tasks,
        out,
        jobs=jobs,
        scheduler=scheduler,
        progress=progress,
        description="reproduction runs",
    )
    rows = [r for r in rows if r["figure"] in figures]
    wall = time.perf_counter() - start
    versions = _versions()
    write_table(rows, out / "results.csv", out / "results.parquet")
    meta = {
        "figures": figures,
        "runs": grid.runs,
        "seed": seed,
        "jobs": jobs,
        "scheduler": scheduler,
        "wall_time_s": wall,
        "n_tasks": len(tasks),
        "version": versions["lstd-mu"],
        "gridworld": grid.to_dict(),
        "pendulum": pendulum.to_dict(),
        "versions": versions,
        "machine": {"platform": platform.platform(), "processor": platform.processor()},
    }
    (out / "config.json").write_text(json.dumps(meta, indent=2) + "\n")
    plot_all(rows, out, figures)
    return write_report(rows, out, figures, meta)


def rebuild_report(out_dir: str | Path) -> Path:
    """Figures and ``report.md`` again from ``results.csv`` and ``config.json`` alone."""
    from ..sweep import read_table

    out = Path(out_dir)
    table, conf = out / "results.csv", out / "config.json"
    for path in (table, conf):
        if not path.exists():
            raise DataError(f"{path}: expected the output of lstdmu reproduce, found no such file")
    rows = read_table(table)
    meta = json.loads(conf.read_text())
    figures = [f for f in FIGURES if any(r["figure"] == f for r in rows)]
    plot_all(rows, out, figures)
    return write_report(rows, out, figures, meta)
