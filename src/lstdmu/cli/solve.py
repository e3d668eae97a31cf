"""``lstdmu solve``: optimise a learnt reward again, on a batch of new dynamics, no expert.

Reads a ``reward.json`` (as ``lstdmu learn`` writes it) and one or more files of
transitions of any behaviour, and solves the reward in the terminal convention it was
learnt under with LSPI, FQI or the kernel solver (:func:`lstdmu.solve`), in the output
folder :func:`lstdmu.solve` owns as ``learn``'s fit does (:mod:`lstdmu.irl.output`):
``policy.json`` (the format ``lstdmu evaluate`` and ``lstdmu collect --policy`` read),
``reward.json`` (the reward solved), ``summary.json``, and the checkpoint from which the
same command run again resumes a stopped LSPI solve (or gives a finished one back). The
bar follows LSPI's iterations (FQI and the kernel solver are one step). This module
parses and prints.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..features.spec import SPEC_HELP
from . import app
from ._common import (
    check_output_dir,
    console,
    describe_os_error,
    fail,
    import_modules,
    parse_options,
    step_progress,
)


def load_data(paths: list[str], env_id: str | None, n_actions: int | None) -> tuple[Any, int, Any]:
    """The transitions of ``paths`` (one batch), the number of actions, ``--env``'s obs space."""
    from .learn import load_files

    _, data, n_actions, obs_space = load_files(paths, env_id, n_actions)
    return data, n_actions, obs_space


def basis_from(features: str | None, reward: Any, data: Any, n_actions: int, obs_space: Any):
    """LSPI's state-action basis: ``--features`` over the data, else the reward's own."""
    from ..features.maps import StateAction
    from ..features.spec import parse_features
    from ..irl.solving import default_basis

    if features is None:
        return default_basis(reward, n_actions)
    obs = np.concatenate([data.observations, data.next_observations])
    return StateAction(parse_features(features, obs, observation_space=obs_space), n_actions)


def lspi_progress(max_iter: int, eps: float):
    """A bar over LSPI's iterations (iteration i of ``max_iter``, the last change against
    ``eps``), in :func:`step_progress`'s form."""
    import contextlib

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    @contextlib.contextmanager
    def bar_context(enabled: bool):
        columns = [
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("change {task.fields[change]} (eps {task.fields[eps]})"),
        ]
        with Progress(*columns, console=console, disable=not enabled, transient=False) as bar:
            task = bar.add_task("lspi: iterations", total=max_iter, change="-", eps=f"{eps:g}")

            def on_step(step: Any) -> None:
                bar.update(task, completed=step.index + 1, change=f"{step.change:.4g}")

            yield bar, task, on_step

    return bar_context


@app.command("solve")
def solve_command(
    reward: Annotated[str, typer.Argument(help="A reward file (reward.json of lstdmu learn).")],
    data: Annotated[
        list[str],
        typer.Argument(
            help="Transitions of the dynamics to solve in (any behaviour): .npz, "
            ".parquet/.pq or minari:DATASET_ID; several are concatenated."
        ),
    ],
    env: Annotated[
        str | None,
        typer.Option(help="A Gymnasium id: observation and action spaces (bounds, counts)."),
    ] = None,
    n_actions: Annotated[
        int | None, typer.Option(help="Actions (default: --env's, else the data's max + 1).")
    ] = None,
    solver: Annotated[
        str,
        typer.Option(
            help="The MDP solver: lspi (the default), fqi (fitted Q-iteration with extra "
            "trees) or kernel (the batch as a finite MDP: exact on tabular data)."
        ),
    ] = "lspi",
    option: Annotated[
        list[str] | None,
        typer.Option(
            help="An option of the solver, KEY=VALUE (repeatable; VALUE a JSON number, true, "
            "false, null, or text), as lstdmu.irl.make_solver takes it: e.g. --option "
            "n_estimators=20 for fqi, --option k=5 for kernel, --option stop=absolute for lspi."
        ),
    ] = None,
    features: Annotated[
        str | None,
        typer.Option(help=f"LSPI's features (default: the reward's own): {SPEC_HELP}."),
    ] = None,
    gamma: Annotated[
        float | None, typer.Option(help="Discount (default: the one the reward was learnt with).")
    ] = None,
    ridge: Annotated[
        float | None, typer.Option(help="lspi: ridge of every LSTD-Q system (default 0.1).")
    ] = None,
    lspi_eps: Annotated[float | None, typer.Option(help="LSPI threshold (default 0.1).")] = None,
    lspi_max_iter: Annotated[
        int | None, typer.Option(help="LSPI iteration cap (default 20).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder (a solve done there is kept).")] = (
        Path("solved")
    ),
    fresh: Annotated[
        bool, typer.Option(help="Discard the checkpoint in OUT and solve again.")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    import_: Annotated[
        list[str] | None,
        typer.Option(
            "--import",
            metavar="MODULE",
            help="Import MODULE first (from the current folder or the environment), so the "
            "feature maps, reward types and solvers it registers are known; repeatable. A saved "
            "file never names a module to import.",
        ),
    ] = None,
) -> None:
    """Optimise a learnt reward on a batch of (new) dynamics: policy.json, reward.json and
    summary.json in OUT.

    No expert data: the reward, learnt once, is optimised again where the world
    changed. lstdmu evaluate and lstdmu collect --policy read OUT/policy.json. Every
    option is checked before any work; a refused run leaves nothing in OUT. OUT is held
    while the command runs (OUT/.lstdmu.lock); the solved policy is saved at once in
    OUT/checkpoint.json and OUT/policies/ (LSPI: every iteration's weights, as it
    finishes), and the same command run again goes on from there: a stopped LSPI solve
    resumes from its last saved iteration to the result of one never stopped, a finished
    solve is given back without solving (--fresh solves again).
    """
    from ..errors import LstdmuError
    from ..irl.output import OutputFolder
    from ..irl.solvers import batch_solvers
    from ..irl.solving import check_options, reward_gamma, solve
    from ..policies.serialize import load_reward

    import_modules(import_)  # the user's registered types (a solver too), before names
    if solver not in batch_solvers():
        fail(f"--solver: expected one of {batch_solvers()}, got {solver!r}")
    lspi_given = {"--ridge": ridge, "--lspi-eps": lspi_eps, "--lspi-max-iter": lspi_max_iter}
    if solver != "lspi" and any(v is not None for v in lspi_given.values()):
        names = ", ".join(k for k, v in lspi_given.items() if v is not None)
        fail(f"{names}: expected --solver lspi (options of LSPI), got --solver {solver}")
    ridge = 0.1 if ridge is None else ridge
    lspi_eps = 0.1 if lspi_eps is None else lspi_eps
    lspi_max_iter = 20 if lspi_max_iter is None else lspi_max_iter
    if not (math.isfinite(ridge) and ridge >= 0.0):
        fail(f"--ridge: expected a finite number >= 0, got {ridge!r}")
    if not (math.isfinite(lspi_eps) and lspi_eps >= 0.0):
        fail(f"--lspi-eps: expected a finite number >= 0, got {lspi_eps!r}")
    if lspi_max_iter < 1:
        fail(f"--lspi-max-iter: expected an integer >= 1, got {lspi_max_iter!r}")
    if gamma is not None and not 0.0 <= gamma < 1.0:
        fail(f"--gamma: expected a discount in [0, 1), got {gamma}")
    options = parse_options(list(option or []))
    try:
        check_options(solver, options)
    except LstdmuError as exc:
        fail(f"--option: {exc}")
    check_output_dir(out)
    folder = OutputFolder(out)
    try:
        folder.check()
    except LstdmuError as exc:
        fail(f"--out: {exc}")
    try:
        learnt = load_reward(reward)
        if getattr(learnt, "theta", None) is None:
            fail(
                f"{reward}: expected a linear reward (with theta), got "
                f"{type(learnt).__name__}: a kernel reward (CSI's regressor='svr') is solved "
                "by lstdmu learn, not solve"
            )
        if gamma is None and learnt.gamma is None:
            fail(f"--gamma: expected a discount ({reward} records none), got none")
        g = reward_gamma(learnt, gamma)
        if not 0.0 <= g < 1.0:
            fail(f"--gamma: expected a discount in [0, 1), got {g}")
        batch, n_act, obs_space = load_data(list(data), env, n_actions)
        basis = basis_from(features, learnt, batch, n_act, obs_space)
        kind = "R(s, a)" if hasattr(learnt, "psi_sa") else "R(s)"
        console.print(
            f"reward: {kind}, {learnt.theta.size} weights, terminal convention "
            f"'{learnt.terminal}', gamma {g:g}; data: {len(batch)} transitions in "
            f"{batch.n_episodes} episodes; LSPI features: {basis.n_features} ({n_act} actions)",
            highlight=False,
        )
        summary = {
            "reward_file": reward,
            "data_files": list(data),
            "n_transitions": len(batch),
            "n_actions": n_act,
            "features": basis.describe(),
        }
        seen = {"replayed": 0, "done": 0}
        bars = lspi_progress(lspi_max_iter, lspi_eps) if solver == "lspi" else None
        with bars(progress) if bars else step_progress(solver, progress) as (bar, _, on_step):

            def step(s: Any) -> None:
                if s.replayed:
                    seen["replayed"] += 1
                elif seen["replayed"] and not seen["done"]:
                    console.print(
                        f"resuming: {seen['replayed']} LSPI iterations saved in {out}, going "
                        f"on from iteration {seen['replayed'] + 1}",
                        highlight=False,
                    )
                if not s.replayed:
                    seen["done"] += 1
                on_step(s)

            try:
                result = solve(
                    learnt,
                    batch,
                    psi_sa=basis,
                    gamma=g,
                    ridge=ridge,
                    eps=lspi_eps,
                    max_iter=lspi_max_iter,
                    solver=solver,
                    solver_options=options,
                    checkpoint_dir=folder,
                    fresh=fresh,
                    on_step=step,
                    summary=summary,
                )
            except KeyboardInterrupt:
                bar.stop()
                kept = seen["replayed"] + seen["done"] if solver == "lspi" else 0
                if kept:
                    console.print(
                        f"interrupted: {kept} LSPI iterations kept in {out}; run the same "
                        "command again to resume from the last",
                        highlight=False,
                    )
                else:
                    console.print(
                        f"interrupted: the solve was not finished, nothing kept in {out}; run "
                        "the same command again to start it over",
                        highlight=False,
                    )
                raise typer.Exit(130) from None
        if result.replayed:
            console.print(f"resuming: the solve is done in {out}", highlight=False)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(describe_os_error(exc, out))
    if result.converged is None:
        how = f"solved ({result.n_iterations} iterations)" if result.n_iterations else "solved"
        console.print(
            f"{solver}: {how}. Measure it with lstdmu evaluate {out}/policy.json ENV",
            highlight=False,
        )
    else:
        state = "converged" if result.converged else "[yellow]not converged[/yellow]"
        last = f"{result.history[-1]:.4g}" if result.history else "-"
        console.print(
            f"{solver}: {state} after {result.n_iterations} iterations (last change "
            f"{last}, eps {lspi_eps:g}). Measure it with lstdmu evaluate {out}/policy.json ENV",
            highlight=False,
        )
    console.print(f"wrote {out}/policy.json, reward.json, summary.json", highlight=False)
