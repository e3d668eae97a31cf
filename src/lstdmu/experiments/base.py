"""The contract of an experiment and the registry that ``reproduce``, ``report`` and the CLI read.

Adding an experiment is writing one module that defines a config dataclass (a subclass of
:class:`~lstdmu.experiments.configs.ExperimentConfig` with a ``runs`` field), the run
function of its sweep tasks, and a subclass of :class:`Experiment`, and registers an
instance::

    @register
    class Chain(Experiment):
        name = "chain"                 # the key of its config in config.json
        figures = ("fig6",)
        config_type = ChainExperiment
        claims = (claim_c6,)           # small functions (Summary, config) -> Claim | None

        def tasks(self, figures, config, seed): ...   # the sweep's Task list
        def plot(self, figure, summary, out, config): ...  # save_figure(fig, out, figure)

The built-in experiments (:data:`BUILTIN`) are imported, and so registered, the first time
the registry is used, and come first in it, in that order; importing
:mod:`lstdmu.experiments` (or its :mod:`~lstdmu.experiments.sweep`) stays light. A module of
your own registers when you import it.
"""

from __future__ import annotations

import abc
import importlib
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from ..errors import DataError

if TYPE_CHECKING:
    from .configs import ExperimentConfig
    from .report import Summary
    from .sweep import Task

__all__ = [
    "BUILTIN",
    "IRL_STOP",
    "LSPI_STOP",
    "Claim",
    "Experiment",
    "experiment_of",
    "figures",
    "register",
    "registered",
]

#: LSPI's stopping rule in every experiment: SPEC 2's ``||w_{k+1} - w_k|| < eps`` (the
#: reproduction's numbers), not the library's scale-free default (:func:`lstdmu.lspi`).
LSPI_STOP = "absolute"

#: Abbeel & Ng's stopping rule in every experiment: SPEC 2's ``t <= eps`` in the units of
#: ``mu`` (the reproduction's numbers), not the library's relative default
#: (:func:`lstdmu.irl.run_apprenticeship_batch`).
IRL_STOP = "absolute"

#: Leading columns of every row an experiment's tasks return.
ROW_COLUMNS = ("figure", "variant", "x", "run", "seed", "metric", "value")


@dataclass(frozen=True)
class Claim:
    """A verdict on one of the paper's claims, with the measured numbers behind it."""

    id: str
    claim: str
    verdict: str  # "confirmed", "partly confirmed" or "refuted"
    numbers: str
    figure: str

    def as_dict(self) -> dict[str, str]:
        return {
            "id": self.id,
            "claim": self.claim,
            "verdict": self.verdict,
            "numbers": self.numbers,
            "figure": self.figure,
        }


ClaimFn = Callable[["Summary", Any], "Claim | None"]


class Experiment(abc.ABC):
    """One experiment of the reproduction: its figures, tasks, plots and claims.

    Class attributes
    ----------------
    name : key of the config in ``config.json`` (and of ``configs=`` in ``reproduce``)
    figures : the figures it draws, e.g. ``("fig2", "fig3")``; unique across experiments
    config_type : its config dataclass (an ``ExperimentConfig`` with a ``runs`` field)
    claims : functions ``(summary, config) -> Claim | None`` (``None``: the rows needed
        are not there)
    notes : a sentence under each figure in ``report.md``
    """

    name: ClassVar[str]
    figures: ClassVar[tuple[str, ...]]
    config_type: ClassVar[type[ExperimentConfig]]
    claims: ClassVar[tuple[ClaimFn, ...]] = ()
    notes: ClassVar[dict[str, str]] = {}

    @abc.abstractmethod
    def tasks(self, figures: Sequence[str], config: Any, seed: int) -> list[Task]:
        """The sweep tasks that the requested ``figures`` (a subset of ``self.figures``) need.

        Each task's ``fn(params, seed)`` returns rows with the columns ``ROW_COLUMNS``.
        Figures that share runs share tasks (one key each).
        """

    @abc.abstractmethod
    def plot(self, figure: str, summary: Summary, out: Path, config: Any) -> list[Path]:
        """Draw ``figure`` from the summary of the table; return the files written."""

    def tables(self, summary: Summary, figures: Sequence[str], config: Any) -> list[str]:
        """Markdown lines of extra tables for ``report.md`` (none by default)."""
        return []


_REGISTRY: dict[str, Experiment] = {}

#: The built-in experiments' modules, in the order of the report's table.
BUILTIN = ("gridworld", "pendulum", "mountaincar")
_loading = False


def _load_builtins() -> None:
    """Import (and so register) the built-in experiments, once."""
    global _loading
    if not _loading:
        _loading = True  # first: their own register() calls come back here
        for name in BUILTIN:
            importlib.import_module(f"{__package__}.{name}")


def register(experiment: Experiment | type[Experiment]) -> Any:
    """Register an experiment (an instance, or a class: then used as a class decorator).

    Raises :class:`~lstdmu.errors.DataError` when its name or one of its figures is taken.
    """
    _load_builtins()  # a clash with a built-in figure is found here, not when it loads
    inst = experiment() if isinstance(experiment, type) else experiment
    if not isinstance(inst, Experiment):
        raise DataError(f"register: expected an Experiment, got {type(inst).__name__}")
    old = _REGISTRY.get(inst.name)
    if old is not None and type(old) is not type(inst):
        raise DataError(f"register: expected a new experiment name, got {inst.name!r} (taken)")
    for other in _REGISTRY.values():
        if other.name != inst.name and set(other.figures) & set(inst.figures):
            taken = sorted(set(other.figures) & set(inst.figures))
            raise DataError(
                f"register: {inst.name!r}: figures {taken} are already drawn by {other.name!r}"
            )
    _REGISTRY[inst.name] = inst
    return experiment


def registered() -> dict[str, Experiment]:
    """The registered experiments by name: the built-in ones, then the others in registration
    order."""
    _load_builtins()
    first = {name: i for i, name in enumerate(BUILTIN)}
    return dict(sorted(_REGISTRY.items(), key=lambda item: first.get(item[0], len(first))))


def _natural(name: str) -> list[Any]:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name)]


def figures() -> tuple[str, ...]:
    """Every registered figure, in natural order (``fig2`` before ``fig10``)."""
    return tuple(sorted((f for e in registered().values() for f in e.figures), key=_natural))


def experiment_of(figure: str) -> Experiment:
    """The experiment that draws ``figure``."""
    for e in registered().values():
        if figure in e.figures:
            return e
    raise DataError(f"figures: expected among {list(figures())} or 'all', got {figure!r}")
