"""``lstdmu solve``: optimise a learnt reward again, on a batch of new dynamics, no expert.

Reads a ``reward.json`` (as ``lstdmu learn`` writes it) and one or more files of
transitions of any behaviour, runs LSPI for the reward in the terminal convention it
was learnt under (:func:`lstdmu.solve`), and writes ``policy.json`` (the format
``lstdmu evaluate`` and ``lstdmu collect --policy`` read) and ``summary.json`` in OUT.
"""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ..features.spec import SPEC_HELP
from . import app
from ._common import check_output_dir, console, fail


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
    solver: Annotated[str, typer.Option(help="The MDP solver: lspi.")] = "lspi",
    features: Annotated[
        str | None,
        typer.Option(help=f"LSPI's features (default: the reward's own): {SPEC_HELP}."),
    ] = None,
    gamma: Annotated[
        float | None, typer.Option(help="Discount (default: the one the reward was learnt with).")
    ] = None,
    ridge: Annotated[float, typer.Option(help="Ridge of every LSTD-Q system.")] = 0.1,
    lspi_eps: Annotated[float, typer.Option(help="LSPI threshold.")] = 0.1,
    lspi_max_iter: Annotated[int, typer.Option(help="LSPI iteration cap.")] = 20,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("solved"),
    progress: Annotated[bool, typer.Option(help="Show progress.")] = True,
) -> None:
    """Optimise a learnt reward on a batch of (new) dynamics: policy.json and summary.json in OUT.

    No expert data: the reward, learnt once, is optimised again where the world
    changed. lstdmu evaluate and lstdmu collect --policy read OUT/policy.json.
    """
    from ..errors import LstdmuError
    from ..irl.solving import SOLVERS, reward_gamma, solve
    from ..policies.serialize import load_reward, save_policy
    from .learn import _write_json

    check_output_dir(out)
    if solver not in SOLVERS:
        fail(f"--solver: expected one of {list(SOLVERS)}, got {solver!r}")
    try:
        learnt = load_reward(reward)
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
        status = console.status(f"{solver}: solving") if progress else nullcontext()
        with status:
            result = solve(
                learnt,
                batch,
                psi_sa=basis,
                gamma=g,
                ridge=ridge,
                eps=lspi_eps,
                max_iter=lspi_max_iter,
                solver=solver,
            )
        out.mkdir(parents=True, exist_ok=True)
        save_policy(result.policy, out / "policy")
        summary = {
            "reward_file": reward,
            "data_files": list(data),
            "n_transitions": len(batch),
            "n_actions": n_act,
            "reward_type": type(learnt).__name__,
            "terminal": learnt.terminal,
            "features": basis.describe(),
            "solver": solver,
            "gamma": g,
            "ridge": ridge,
            "lspi_eps": lspi_eps,
            "lspi_max_iter": lspi_max_iter,
            "n_iterations": result.n_iterations,
            "converged": result.converged,
            "history": result.history,
        }
        _write_json(out / "summary.json", summary)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(f"{exc.filename or ''}: {exc.strerror or exc}")
    how = "converged" if result.converged else "[yellow]not converged[/yellow]"
    console.print(
        f"{solver}: {how} after {result.n_iterations} iterations (last change "
        f"{result.history[-1]:.4g}, eps {lspi_eps:g}). Measure it with lstdmu evaluate "
        f"{out}/policy.json ENV",
        highlight=False,
    )
    console.print(f"wrote {out}/policy.json, summary.json", highlight=False)
