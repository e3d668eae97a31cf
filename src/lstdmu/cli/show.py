"""``lstdmu show``: a learnt reward drawn over the state space, beside the true one.

A heat map over two chosen dimensions of a continuous observation (the others fixed at
``--fix`` or at the middle of their range), the GridWorld as its grid, any other
discrete space as a strip of states. A state-action reward is drawn for one action
(``--action``) or its maximum over actions. Beside it: the environment's own reward
when it knows one (``state_rewards``: the project's environments), and, given
``--data`` (a batch to re-solve the reward on) or ``--policy`` (a saved greedy
policy), the value ``max_a Q(s, a)`` of that policy. Matplotlib is imported only here.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from . import app
from ._common import check_output_file, console, fail

RESOLUTION = 60  # grid points per axis of a continuous heat map


@dataclass
class Panel:
    """One heat map: ``values[row, col]``, rows along the second axis (drawn upwards)."""

    title: str
    values: np.ndarray
    extent: tuple[float, float, float, float] | None  # None: integer cells
    xlabel: str
    ylabel: str


@dataclass
class StateGrid:
    """The observations a heat map is computed on, and how to lay their values out."""

    observations: np.ndarray
    shape: tuple[int, int]
    extent: tuple[float, float, float, float] | None
    xlabel: str
    ylabel: str

    def panel(self, title: str, values: np.ndarray) -> Panel:
        v = np.asarray(values, dtype=np.float64).reshape(self.shape)
        return Panel(title, v, self.extent, self.xlabel, self.ylabel)


def _feature_box(desc: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """The box a feature description covers (Fourier's, RBF centres' with one width)."""
    kind = desc.get("type")
    if kind in ("StateAction", "ScaledFeatures"):
        return _feature_box(desc["base"])
    if kind == "Fourier":
        return np.asarray(desc["low"], float), np.asarray(desc["high"], float)
    if kind == "RBF":
        c, s = np.asarray(desc["centers"], float), np.asarray(desc["sigma"], float)
        c = c.reshape(len(c), -1)
        return c.min(axis=0) - s.reshape(-1)[: c.shape[1]].min(), c.max(axis=0) + s.min()
    return None


def _reward_features(reward: Any) -> Any:
    return reward.psi_sa.base if hasattr(reward, "psi_sa") else reward.phi


def state_grid(
    reward: Any,
    obs_space: Any,
    *,
    dims: tuple[int, int] = (0, 1),
    fix: dict[int, float] | None = None,
    data: Any = None,
    resolution: int = RESOLUTION,
    grid_width: int | None = None,
) -> StateGrid:
    """The states to draw: every state of a discrete space, else a grid over ``dims``.

    A continuous dimension's range: the observation space's bounds where finite, else the
    box the reward's features cover, else the data's range.
    """
    import gymnasium as gym

    fix = dict(fix or {})
    if isinstance(obs_space, gym.spaces.Discrete):
        n = int(obs_space.n)
        states = np.arange(n, dtype=np.int64) + int(obs_space.start)
        if grid_width and n % grid_width == 0:  # s = x + width y, y upwards
            return StateGrid(states, (n // grid_width, grid_width), None, "x", "y")
        return StateGrid(states, (1, n), None, "state", "")
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"expected a Discrete or a 1-D Box observation space, got {obs_space}")
    d = obs_space.shape[0]
    i, j = dims
    if d < 2:
        dims = (0, 0)
    for k in (*dims, *fix):
        if not 0 <= k < d:
            raise ValueError(f"--dims/--fix: expected dimensions in [0, {d}), got {k}")
    if d >= 2 and i == j:
        raise ValueError(f"--dims: expected two different dimensions, got {i},{j}")
    low = np.asarray(obs_space.low, float).copy()
    high = np.asarray(obs_space.high, float).copy()
    box = _feature_box(_reward_features(reward).describe())
    for k in range(d):
        if np.isfinite(low[k]) and np.isfinite(high[k]):
            continue
        if box is not None and len(box[0]) == d:
            low[k], high[k] = box[0][k], box[1][k]
        elif data is not None:
            obs = np.concatenate([data.observations, data.next_observations]).reshape(-1, d)
            low[k], high[k] = obs[:, k].min(), obs[:, k].max()
        else:
            raise ValueError(
                f"dimension {k} is unbounded in the observation space and the reward's features "
                "give no range: give --data to take it from the data"
            )
    middle = (low + high) / 2
    xs = np.linspace(low[i], high[i], resolution)
    if d < 2:
        obs = xs[:, None]
        return StateGrid(obs, (1, resolution), (low[i], high[i], 0.0, 1.0), f"s[{i}]", "")
    ys = np.linspace(low[j], high[j], resolution)
    gx, gy = np.meshgrid(xs, ys)  # rows: y
    obs = np.tile(middle, (gx.size, 1))
    for k, v in fix.items():
        obs[:, k] = v
    obs[:, i], obs[:, j] = gx.ravel(), gy.ravel()
    return StateGrid(obs, gx.shape, (low[i], high[i], low[j], high[j]), f"s[{i}]", f"s[{j}]")


def reward_values(reward: Any, observations: np.ndarray, action: int | None) -> np.ndarray:
    """``R(s)``, or ``R(s, action)`` / ``max_a R(s, a)`` for a state-action reward."""
    if hasattr(reward, "psi_sa"):
        every = reward.all_actions(observations)
        return every.max(axis=1) if action is None else every[:, action]
    return reward(observations)


def true_values(env: Any, observations: np.ndarray) -> np.ndarray | None:
    """The environment's own state reward ``state_rewards`` on ``observations``, if it has one."""
    fn = getattr(env.unwrapped, "state_rewards", None)
    if not callable(fn):
        return None
    if len(inspect.signature(fn).parameters) == 0:  # a finite env's table (GridWorld)
        return np.asarray(fn(), dtype=np.float64)[np.asarray(observations, dtype=np.int64)]
    return np.asarray(fn(observations), dtype=np.float64)


def panels(
    reward: Any,
    env: Any,
    grid: StateGrid,
    *,
    action: int | None = None,
    policy: Any = None,
) -> list[Panel]:
    """The learnt reward, the true one (when known) and ``policy``'s ``max_a Q`` (when given)."""
    sa = hasattr(reward, "psi_sa")
    what = "R(s)" if not sa else ("max_a R(s, a)" if action is None else f"R(s, a={action})")
    out = [grid.panel(f"learnt reward {what}", reward_values(reward, grid.observations, action))]
    truth = true_values(env, grid.observations)
    if truth is not None:
        out.append(grid.panel("true reward R(s)", truth))
    if policy is not None:
        q = policy.q_values(grid.observations)
        out.append(grid.panel("value max_a Q(s, a) of the re-solved policy", q.max(axis=1)))
    return out


def figure(items: list[Panel], title: str) -> Any:
    """One matplotlib Figure (no pyplot) with a heat map and colour bar per panel."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.6 * len(items), 4.2), layout="constrained")
    for k, p in enumerate(items):
        ax = fig.add_subplot(1, len(items), k + 1)
        if p.extent is None:
            ny, nx = p.values.shape
            img = ax.imshow(
                p.values,
                origin="lower",
                cmap="viridis",
                interpolation="nearest",
                extent=(-0.5, nx - 0.5, -0.5, ny - 0.5),
            )
            if nx * ny <= 100:  # small grids: the values written in
                lo, hi = float(p.values.min()), float(p.values.max())
                for y in range(ny):
                    for x in range(nx):
                        light = hi > lo and (p.values[y, x] - lo) / (hi - lo) > 0.6
                        ax.text(
                            x,
                            y,
                            f"{p.values[y, x]:.2g}",
                            ha="center",
                            va="center",
                            color="k" if light else "w",
                            fontsize=7,
                        )
            ax.set_xticks(range(nx))
            ax.set_yticks(range(ny) if ny > 1 else [])
        else:
            img = ax.imshow(
                p.values,
                origin="lower",
                cmap="viridis",
                extent=p.extent,
                aspect="auto",
                interpolation="nearest",
            )
        ax.set_title(p.title, fontsize=9)
        ax.set_xlabel(p.xlabel)
        ax.set_ylabel(p.ylabel)
        fig.colorbar(img, ax=ax, shrink=0.85)
    fig.suptitle(title, fontsize=10)
    return fig


def _parse_dims(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return int(parts[0]), int(parts[1])
    except ValueError:
        fail(f"--dims: expected two dimensions 'I,J' (e.g. 0,1), got {text!r}")


def _parse_fix(text: str | None) -> dict[int, float]:
    out: dict[int, float] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        k, sep, v = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[int(k)] = float(v)
        except ValueError:
            fail(f"--fix: expected DIM=VALUE pairs, comma-separated (e.g. 2=0,3=0.5), got {text!r}")
    return out


@app.command("show")
def show_command(
    reward: Annotated[str, typer.Argument(help="A reward file (reward.json of lstdmu learn).")],
    env: Annotated[str, typer.Option(help="A Gymnasium id: the state space to draw over.")],
    out: Annotated[Path, typer.Option(help="The image to write (.png, .pdf, .svg).")] = Path(
        "reward.png"
    ),
    dims: Annotated[str, typer.Option(help="The two observation dimensions drawn.")] = "0,1",
    fix: Annotated[
        str | None,
        typer.Option(
            help="Values of the other dimensions, DIM=VALUE,... (default: the middle "
            "of their range)."
        ),
    ] = None,
    action: Annotated[
        int | None,
        typer.Option(
            help="For a state-action reward: the action drawn (default: the maximum over actions)."
        ),
    ] = None,
    data: Annotated[
        list[str] | None,
        typer.Option(
            help="Transitions to re-solve the reward on (lstdmu solve): its value is "
            "drawn too; repeatable."
        ),
    ] = None,
    policy: Annotated[
        str | None, typer.Option(help="A saved greedy policy whose max_a Q is drawn.")
    ] = None,
    gamma: Annotated[
        float | None, typer.Option(help="Discount of the re-solve (default: the reward's).")
    ] = None,
    resolution: Annotated[int, typer.Option(help="Grid points per axis.")] = RESOLUTION,
) -> None:
    """Draw a learnt reward over the state space (beside the true one) into OUT."""
    from .._atomic import atomic_path
    from ..errors import LstdmuError
    from ..policies.serialize import load_policy, load_reward
    from .evaluate import FIGURE_SUFFIXES
    from .learn import _make_env

    check_output_file(out)
    if out.suffix not in FIGURE_SUFFIXES:
        fail(f"--out: expected a file ending in one of {FIGURE_SUFFIXES}, got {out}")
    if data and policy:
        fail("--data and --policy: expected at most one of them, got both")
    if resolution < 2:
        fail(f"--resolution: expected at least 2 points, got {resolution}")
    pair = _parse_dims(dims)
    fixed = _parse_fix(fix)
    try:
        learnt = load_reward(reward)
        if action is not None:
            n_act = learnt.psi_sa.n_actions if hasattr(learnt, "psi_sa") else None
            if n_act is None:
                fail("--action: expected a state-action reward R(s, a), got a state reward R(s)")
            if not 0 <= action < n_act:
                fail(f"--action: expected an action in [0, {n_act}), got {action}")
        gym_env = _make_env(env)
        batch = greedy = None
        if data:
            from ..irl.solving import solve
            from .solve import load_data

            batch, n_act, _ = load_data(list(data), env, None)
            with console.status("lspi: solving"):
                greedy = solve(learnt, batch, n_actions=n_act, gamma=gamma).policy
        elif policy:
            greedy = load_policy(policy)
            if not callable(getattr(greedy, "q_values", None)):
                fail(f"--policy: expected a greedy policy (with Q-values), got {greedy!r:.80}")
        from ..envs.gridworld import GridWorldEnv

        u = gym_env.unwrapped
        width = u.size if isinstance(u, GridWorldEnv) else None
        try:
            grid = state_grid(
                learnt,
                gym_env.observation_space,
                dims=pair,
                fix=fixed,
                data=batch,
                resolution=resolution,
                grid_width=width,
            )
        except ValueError as exc:
            fail(f"--env {env}: {exc}")
        items = panels(learnt, gym_env, grid, action=action, policy=greedy)
        gym_env.close()
        fig = figure(items, f"{reward} on {env}")
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format=out.suffix[1:], dpi=110)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(f"{exc.filename or ''}: {exc.strerror or exc}")
    console.print(f"wrote {out} ({len(items)} panels)", highlight=False)
