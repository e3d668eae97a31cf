"""``lstdmu reproduce`` and ``lstdmu report``: the paper's figures.

A user's mistake is one ``error:`` line and exit code 2, checked before any work. An
interrupt (Ctrl-C, or SIGTERM) stops the workers, says how to resume (the same command)
and exits 130 (143 for SIGTERM).
"""

from __future__ import annotations

import contextlib
import shlex
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from . import app
from ._common import check_output_dir, console, describe_os_error, fail, warn

# the built-in experiments' figures, named without importing them (seconds) for --help;
# a test checks them against lstdmu.experiments.figures()
_FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6")


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that the sweep cleans up as on Ctrl-C."""


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    def handler(signum, frame):  # noqa: ARG001
        raise _Terminated

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _warn(message: str) -> None:
    warn(message)


def _interrupted(exc: KeyboardInterrupt, out: Path) -> None:
    what = "terminated (SIGTERM)" if isinstance(exc, _Terminated) else "interrupted"
    n = sum(1 for _ in (out / "runs").rglob("*.json")) if (out / "runs").is_dir() else 0
    command = shlex.join(["lstdmu", *sys.argv[1:]]) if sys.argv[1:] else "the same command"
    console.print(
        f"{what}: {n} finished runs are saved in {out}/runs. Run the same command again to "
        f"resume: {command}",
        markup=False,
        highlight=False,
    )
    raise typer.Exit(143 if isinstance(exc, _Terminated) else 130)


@app.command()
def reproduce(
    figures: Annotated[
        list[str], typer.Argument(help=f"Figures to reproduce ({', '.join(_FIGURES)}), or 'all'.")
    ],
    runs: Annotated[int | None, typer.Option(help="Runs per point (default: 100, SPEC 4).")] = None,
    jobs: Annotated[int, typer.Option(help="Parallel processes (joblib); -1 = all cores.")] = 1,
    scheduler: Annotated[
        str | None, typer.Option(help="Address of a Dask scheduler to run the sweep on.")
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder (resumes what is already done).")] = Path(
        "results"
    ),
    seed: Annotated[int, typer.Option(help="Base seed; every run's seed derives from it.")] = 0,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
) -> None:
    """Reproduce the paper's experiments: table, figures (PNG, PDF) and report.md in OUT.

    Rerunning the same command on the same OUT resumes (finished runs are verified and
    reused). One process at a time may use OUT.
    """
    from ..errors import LstdmuError
    from ..experiments.reproduce import reproduce as run

    names = list(dict.fromkeys(figures))
    unknown = [f for f in names if f not in (*_FIGURES, "all")]
    if unknown:
        fail(f"FIGURES: expected among {', '.join(_FIGURES)} or all, got {', '.join(unknown)}")
    if "all" in names:
        names = ["all"]
    if runs is not None and runs < 1:
        fail(f"--runs: expected a positive integer, got {runs}")
    if jobs == 0:
        fail("--jobs: expected a non-zero integer (-1 = all cores), got 0")
    if seed < 0:
        fail(f"--seed: expected a non-negative integer, got {seed}")
    if scheduler is not None and not scheduler.strip():
        fail("--scheduler: expected an address such as tcp://host:8786, got an empty string")
    check_output_dir(out)
    try:
        with _sigterm_as_interrupt():
            report = run(
                names,
                out,
                runs=runs,
                jobs=jobs,
                scheduler=scheduler,
                seed=seed,
                progress=progress,
                notify=_warn,
            )
    except KeyboardInterrupt as exc:
        _interrupted(exc, out)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:  # a disk full or a folder made read-only while running
        fail(describe_os_error(exc, out))
    console.print(Text.assemble("report: ", (str(report), "bold")))


@app.command()
def report(
    out: Annotated[Path, typer.Argument(help="Folder written by lstdmu reproduce.")],
) -> None:
    """Rebuild the figures and report.md of a reproduction from its results.csv."""
    from ..errors import LstdmuError
    from ..experiments.reproduce import rebuild_report

    if out.exists() and not out.is_dir():
        fail(f"OUT: expected the folder written by lstdmu reproduce, got the file {out}")
    check_output_dir(out, "OUT")
    try:
        path = rebuild_report(out, notify=_warn)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(describe_os_error(exc, out))
    console.print(Text.assemble("report: ", (str(path), "bold")))
