"""What every command shares: the error convention and output-path checks.

A user's mistake is one ``error: ...`` line on stderr and exit code 2, never a
traceback; output paths are checked before any work starts. Messages print
literally: a ``[...]`` in a message (a list, a path) is text, never Rich markup.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NoReturn

import typer
from rich.console import Console
from rich.text import Text

__all__ = [
    "check_output_dir",
    "check_output_file",
    "console",
    "describe_os_error",
    "fail",
    "make_env",
    "parse_options",
    "print_warnings",
    "say",
    "step_progress",
    "warn",
]

console = Console(stderr=True, soft_wrap=True)  # paths and messages never cut

# what the system's words for these errors leave unsaid
_OS_HINTS = {
    errno.EFBIG: "the file size limit, ulimit -f, is reached",
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is reached",
}


def describe_os_error(exc: OSError, where: object = None) -> str:
    """``FILE: reason`` for an OSError; ``where`` names the file when the error does not
    (a failed write carries no file name)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    hint = _OS_HINTS.get(exc.errno) if exc.errno is not None else None
    if hint and hint not in reason:
        reason = f"{reason} ({hint})"
    subject = exc.filename if exc.filename not in (None, "") else where
    if exc.filename2 not in (None, ""):
        subject = f"{subject} -> {exc.filename2}"
    return reason if subject in (None, "") else f"{subject}: {reason}"


def _text(message: object) -> str:
    if isinstance(message, OSError):
        return describe_os_error(message)
    text = str(message)
    return text[2:] if text.startswith(": ") else text  # an OSError's empty file name


def say(label: str, style: str, message: object) -> None:
    """``label: message`` on stderr, the label in ``style``, the message literally."""
    console.print(Text.assemble((f"{label}:", style), " ", _text(message)), highlight=False)


def fail(message: object, code: int = 2) -> NoReturn:
    """Print ``error: message`` and exit with ``code`` (2: a user's mistake).

    ``message`` may be an OSError (then ``FILE: reason``)."""
    say("error", "red", message)
    raise typer.Exit(code)


def warn(message: object) -> None:
    """Print ``warning: message`` on stderr (literally)."""
    say("warning", "yellow", message)


def _writable_dir(folder: Path, what: str) -> None:
    probe = folder
    while not probe.exists():  # the nearest existing ancestor decides
        probe = probe.parent
    if not probe.is_dir():
        fail(f"{what}: expected a folder, got the file {probe}")
    if not os.access(probe, os.W_OK | os.X_OK):
        fail(f"{what}: expected a writable folder, got {probe} (not writable)")
    # a file really created (and removed at once): permission bits say nothing for root,
    # and some file systems (/proc, read-only mounts) refuse files anyway
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        fail(f"{what}: expected a writable folder, got {probe} ({exc.strerror or exc})")


def check_output_dir(path: Path, what: str = "--out") -> Path:
    """Fail unless ``path`` is (or can be created as) a writable folder."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        fail(f"{what}: expected a folder, got the file {path}")
    _writable_dir(path, what)
    return path


def check_output_file(path: Path, what: str = "--out") -> Path:
    """Fail unless ``path`` can be written as a file (its folder exists or can be made)."""
    path = Path(path)
    if path.is_dir():
        fail(f"{what}: expected a file path, got the folder {path}")
    _writable_dir(path.parent if str(path.parent) else Path("."), what)
    return path


def make_env(env_id: str, what: str, num_envs: int = 1, vectorization: str = "sync", **kwargs: Any):
    """``gym.make`` (``gym.make_vec`` when ``num_envs > 1``); an id that names no registered
    environment, or a ``module:Env`` whose module does not import, fails with one line."""
    import gymnasium as gym

    try:
        if num_envs > 1:
            return gym.make_vec(
                env_id, num_envs=num_envs, vectorization_mode=vectorization, **kwargs
            )
        return gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        fail(f"{what}: expected a registered Gymnasium id, got {env_id!r} ({exc})")
    except ImportError as exc:  # "module:Env-v0" imports the module first
        fail(
            f"{what}: expected a registered Gymnasium id, got {env_id!r}, whose "
            f"module does not import ({type(exc).__name__}: {exc})"
        )


_SEEN: dict[type, int] = {}  # warning kind -> how many more than the one shown


def print_warnings() -> None:
    """Show lstdmu's own warnings as ``warning: ...`` lines (no source line), once per kind.

    The first warning of each kind (its class) in a command is printed in full; later ones
    of that kind are counted, and :func:`summarise_warnings` (called as the command ends)
    says in one line how many more there were, so that a long run (``reproduce``: hundreds
    of estimates) keeps its output on one screen.
    """
    import warnings

    from ..errors import LstdmuWarning

    _SEEN.clear()
    previous = warnings.showwarning
    if getattr(previous, "_lstdmu", False):
        return

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
        if not issubclass(category, LstdmuWarning):
            previous(message, category, filename, lineno, file, line)
        elif category in _SEEN:
            _SEEN[category] += 1
        else:
            _SEEN[category] = 0
            warn(message)

    show._lstdmu = True  # type: ignore[attr-defined]
    warnings.showwarning = show


def summarise_warnings() -> None:
    """One line per kind of warning shown more than once: how many more there were."""
    for category, more in _SEEN.items():
        if more:
            warn(f"{more} more {category.__name__} like the one above (shown once per kind)")
    _SEEN.clear()


@contextlib.contextmanager
def step_progress(name: str, enabled: bool) -> Iterator[tuple[Any, Any, Callable[[Any], None]]]:
    """A progress bar of a resumable fit's or solve's steps (``learn``, ``solve``): yields
    the bar, its task and the ``on_step`` that advances it (a :class:`lstdmu.irl.FitStep`, with
    its estimated error and ``t`` where the learner reports them)."""
    import math

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("error {task.fields[error]}  t {task.fields[t]}"),
    ]
    with Progress(*columns, console=console, disable=not enabled, transient=False) as bar:
        task = bar.add_task(f"{name}: steps", total=None, error="-", t="-")

        def on_step(step: Any) -> None:
            error = "-" if math.isnan(step.estimated_error) else f"{step.estimated_error:.4g}"
            t = "-" if math.isnan(step.t) else f"{step.t:.4g}"
            bar.update(task, total=step.total, completed=step.index + 1, error=error, t=t)

        yield bar, task, on_step


def parse_options(values: list[str]) -> dict[str, Any]:
    """``--option KEY=VALUE`` (repeatable): the value as a JSON scalar (``3``, ``0.5``,
    ``true``, ``null``, ``"text"``), else as the text itself."""
    out: dict[str, Any] = {}
    for item in values:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            fail(f"--option: expected KEY=VALUE with KEY a name, got {item!r}")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        if isinstance(value, list | dict):
            fail(f"--option {key}: expected a number, true, false, null or text, got {text!r}")
        if isinstance(value, float) and not math.isfinite(value):
            fail(f"--option {key}: expected a finite number, got {text!r}")
        if key in out:
            fail(f"--option {key}: expected once, got twice")
        out[key] = value
    return out
