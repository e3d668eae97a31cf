"""One-line ``repr`` for everything, and the progress bar of a learner's loop.

- :func:`short` and :func:`short_repr`: a one-line ``repr`` (arrays by shape, long
  values by their class), for dataclasses of results, estimates and solvers.
- :func:`progress`: the bar of ``fit(verbose=True)``, shown only on a terminal.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

__all__ = ["CountedSolver", "progress", "short", "short_repr"]

MAX_REPR = 60  # characters of one value in a repr before it is named by its class


def short(value: Any, limit: int = MAX_REPR) -> str:
    """A one-line description of ``value``: arrays by shape and dtype, anything long by
    its class."""
    if isinstance(value, np.ndarray):
        if value.size <= 4 and value.ndim <= 1:
            return np.array2string(value, separator=", ", precision=4)
        return f"array({'x'.join(map(str, value.shape)) or '()'}, {value.dtype})"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple) and len(value) > 4:
        return f"{type(value).__name__} of {len(value)}"
    text = repr(value)
    if "\n" in text or len(text) > limit:
        return f"{type(value).__name__}(...)"
    return text


def short_repr(self: Any) -> str:
    """A dataclass's fields on one line (``__repr__ = short_repr`` in its body)."""
    parts = [f"{f.name}={short(getattr(self, f.name))}" for f in dataclasses.fields(self)
             if f.repr and f.name != "_"]  # fmt: skip
    return f"{type(self).__name__}({', '.join(parts)})"


# ------------------------------------------------------------------ progress
@contextlib.contextmanager
def progress(verbose: Any, description: str, total: float | None) -> Iterator[Callable[..., None]]:
    """``advance(k=1, **fields)``: a rich bar on stderr while the block runs, when
    ``verbose`` and stderr is a terminal (Jupyter included); a no-op otherwise."""
    if not verbose:
        yield lambda *a, **k: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    console = Console(stderr=True)
    shown = console.is_terminal or console.is_jupyter
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[note]}"))  # fmt: skip
    with Progress(*columns, console=console, transient=True, disable=not shown) as bar:
        task = bar.add_task(description, total=total, note="")

        def advance(k: float = 1, **fields: Any) -> None:
            note = "  ".join(f"{key} {short(v)}" for key, v in fields.items())
            bar.update(task, advance=k, note=note)

        yield advance


class CountedSolver:
    """``solver`` whose every ``solve`` advances a progress bar (for a learner's loop)."""

    def __init__(self, solver: Any, advance: Callable[..., None]) -> None:
        self._solver, self._advance = solver, advance

    def solve(self, reward: Any) -> Any:
        out = self._solver.solve(reward)
        self._advance()
        return out

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._solver, name)
