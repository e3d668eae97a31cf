"""The reproduction driver: the registered experiments' tasks, the sweep, table, figures, report.

Output folder (all written atomically): ``runs/`` (one verified file per task, see
:mod:`lstdmu.experiments.sweep`), ``results.csv`` and ``results.parquet``, ``config.json`` (every
setting, the versions, the backend and the wall time), ``figN.png`` / ``figN.pdf`` and
``report.md``. The table, the figures and the report depend only on the configs and the
seed: they are the same bytes whatever the number of jobs or the backend. The folder is
held by one process at a time (``.lstdmu.lock``, see :func:`lstdmu.experiments.sweep.folder_lock`).
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Any

from .._atomic import atomic_open
from .._json import read_json
from ..errors import DataError
from .base import ROW_COLUMNS, registered
from .base import figures as registered_figures
from .configs import GridWorldExperiment, PendulumExperiment
from .report import plot_all, write_report
from .sweep import Task, folder_lock, run_sweep, write_table

__all__ = ["build_tasks", "rebuild_report", "reproduce", "resolve_configs"]

GRID_FN = "lstdmu.experiments.gridworld:grid_run"
PENDULUM_FN = "lstdmu.experiments.pendulum:pendulum_run"


def __getattr__(name: str) -> Any:
    if name == "FIGURES":  # noqa: RET503  # the registered figures (an experiment may register later)
        return registered_figures()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _figures(figures: Sequence[str]) -> list[str]:
    if isinstance(figures, str):
        figures = [figures]
    known = registered_figures()
    if list(figures) == ["all"]:
        return list(known)
    unknown = [f for f in figures if f not in known]
    if unknown or not figures:
        raise DataError(
            f"figures: expected among {list(known)} or 'all', got "
            f"{', '.join(map(repr, unknown)) if unknown else 'none'}"
        )
    return list(dict.fromkeys(figures))


def resolve_configs(
    grid: GridWorldExperiment | None = None,
    pendulum: PendulumExperiment | None = None,
    configs: Mapping[str, Any] | None = None,
    runs: int | None = None,
) -> dict[str, Any]:
    """Each registered experiment's config: given (``grid``, ``pendulum`` or ``configs`` by
    experiment name) or the defaults; ``runs`` overrides every config's number of runs."""
    given = dict(configs or {})
    if grid is not None:
        given["gridworld"] = grid
    if pendulum is not None:
        given["pendulum"] = pendulum
    unknown = set(given) - set(registered())
    if unknown:
        raise DataError(
            f"configs: expected experiment names among {sorted(registered())}, got "
            f"{sorted(unknown)}"
        )
    if runs is not None and (type(runs) is not int or runs < 1):
        raise DataError(f"runs: expected a positive integer, got {runs!r}")
    out = {}
    for name, exp in registered().items():
        cfg = given.get(name) or exp.config_type()
        if not isinstance(cfg, exp.config_type):
            raise DataError(
                f"configs[{name!r}]: expected a {exp.config_type.__name__}, got "
                f"{type(cfg).__name__}"
            )
        out[name] = replace(cfg, runs=runs) if runs is not None else cfg
    return out


def build_tasks(
    figures: Sequence[str],
    grid: GridWorldExperiment | None = None,
    pendulum: PendulumExperiment | None = None,
    seed: int = 0,
    *,
    configs: Mapping[str, Any] | None = None,
) -> list[Task]:
    """The runs the figures need, experiment by experiment in registration order.

    Figures that share runs (1 and 5, 2 and 3) share tasks.
    """
    figures = _figures(figures)
    cfgs = resolve_configs(grid, pendulum, configs)
    tasks: list[Task] = []
    for name, exp in registered().items():
        wanted = [f for f in figures if f in exp.figures]
        if wanted:
            tasks += exp.tasks(wanted, cfgs[name], seed)
    return tasks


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


def _check_seed(seed: Any) -> int:
    if type(seed) is not int or seed < 0:
        raise DataError(f"seed: expected a non-negative integer, got {seed!r}")
    return seed


def _check_out(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(f"out: expected a folder, got the file {out}")
    return out


def reproduce(
    figures: Sequence[str],
    out_dir: str | Path,
    *,
    runs: int | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
    seed: int = 0,
    progress: bool = True,
    grid: GridWorldExperiment | None = None,
    pendulum: PendulumExperiment | None = None,
    configs: Mapping[str, Any] | None = None,
    notify: Callable[[str], None] | None = None,
) -> Path:
    """Run (or resume) the sweep for ``figures`` and write the table, figures and report.

    ``figures``: registered figure names or ``["all"]``. ``runs`` overrides every config's
    number of runs per point. ``configs`` maps experiment names to configs (``grid`` and
    ``pendulum`` are shortcuts). ``notify`` receives the sweep's messages (run files kept
    aside as corrupt, a stale lock taken over); default: warnings. Returns the report's
    path. Raises :class:`~lstdmu.errors.DataError` before any work for bad arguments or
    a folder held by another process.
    """
    figures = _figures(figures)
    cfgs = resolve_configs(grid, pendulum, configs, runs)
    seed = _check_seed(seed)
    if type(jobs) is not int or jobs == 0:
        raise DataError(f"jobs: expected a non-zero integer (-1 = all cores), got {jobs!r}")
    out = _check_out(out_dir)
    settings = {"figures": figures, "runs": runs, "seed": seed, "jobs": jobs}
    with folder_lock(out, settings, notify=notify):
        tasks = build_tasks(figures, seed=seed, configs=cfgs)
        start = time.perf_counter()
        rows = run_sweep(
            tasks,
            out,
            jobs=jobs,
            scheduler=scheduler,
            progress=progress,
            description="reproduction runs",
            columns=ROW_COLUMNS,
            notify=notify,
        )
        rows = [r for r in rows if r["figure"] in figures]
        wall = time.perf_counter() - start
        versions = _versions()
        first = next(iter(cfgs.values()))
        write_table(rows, out / "results.csv", out / "results.parquet")
        meta = {
            "figures": figures,
            "runs": first.runs,
            "seed": seed,
            "jobs": jobs,
            "scheduler": scheduler if scheduler is None or isinstance(scheduler, str) else "client",
            "wall_time_s": wall,
            "n_tasks": len(tasks),
            "version": versions["lstd-mu"],
            **{name: cfg.to_dict() for name, cfg in cfgs.items()},
            "versions": versions,
            "machine": {"platform": platform.platform(), "processor": platform.processor()},
        }
        with atomic_open(out / "config.json") as fh:
            fh.write(json.dumps(meta, indent=2) + "\n")
        plot_all(rows, out, figures, cfgs)
        return write_report(rows, out, figures, meta)


def rebuild_report(out_dir: str | Path, *, notify: Callable[[str], None] | None = None) -> Path:
    """Figures and ``report.md`` again from ``results.csv`` and ``config.json`` alone."""
    from .sweep import read_table

    out = _check_out(out_dir)
    table, conf = out / "results.csv", out / "config.json"
    for path in (table, conf):
        if not path.is_file():
            raise DataError(f"{path}: expected the output of lstdmu reproduce, found no such file")
    with folder_lock(out, {"command": "report"}, notify=notify):
        rows = read_table(table)
        try:
            meta = read_json(conf)  # bounded nesting and size
        except DataError as exc:
            why = str(exc).removeprefix(f"{conf}: ")
            raise DataError(
                f"{conf}: expected the JSON written by lstdmu reproduce ({why})"
            ) from None
        if not isinstance(meta, dict):
            raise DataError(f"{conf}: expected a JSON object, got {type(meta).__name__}")
        missing = [
            c for c in ("figure", "variant", "x", "metric", "value") if rows and c not in rows[0]
        ]
        if missing:
            raise DataError(f"{table}: expected the columns of lstdmu reproduce, missing {missing}")
        present = {r["figure"] for r in rows}
        figures = [f for f in registered_figures() if f in present]
        configs = {}
        for name, exp in registered().items():
            if isinstance(meta.get(name), dict):
                configs[name] = exp.config_type.from_dict(meta[name])
        plot_all(rows, out, figures, configs)
        return write_report(rows, out, figures, meta)
