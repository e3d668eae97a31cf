"""``lstdmu collect``, ``info``, ``convert`` and ``clean``: datasets on the command line.

Every mistake of the user is one ``error: ...`` line and exit code 2 (see
:mod:`lstdmu.cli._common`); outputs are checked before any work starts.
"""

from __future__ import annotations

import copy
import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from .._json import loads_limited
from ..errors import DataError
from . import app
from ._common import check_output_dir, check_output_file, describe_os_error, fail, make_env
from ._common import console as errors

console = Console(soft_wrap=True, markup=False)  # paths never cut; "[...]" is text

_MINARI = "minari:"


class Vectorization(StrEnum):
    sync = "sync"
    async_ = "async"


def _check_dataset_out(out: str, what: str) -> None:
    """The extension names a format and the file can be written: else fail, before work."""
    from ..errors import DataError
    from ..io.files import file_format

    try:
        kind = file_format(out)
    except DataError as exc:
        fail(f"{what}: {exc}")
    if kind == "minari":
        _check_minari_out(out[len(_MINARI) :], what)
    else:
        check_output_file(Path(out), what)


def _check_minari_out(dataset_id: str, what: str) -> None:
    """A well-formed id of a dataset that does not exist yet (Minari would refuse later)."""
    try:
        from minari.dataset.minari_dataset import parse_dataset_id
        from minari.storage.datasets_root_dir import get_dataset_path
    except ImportError:
        fail(f"{what}: minari:ID needs the optional dependencies: pip install 'lstd-mu[minari]'")
    try:
        parse_dataset_id(dataset_id)
    except ValueError as exc:
        fail(f"{what}: expected minari:(NAMESPACE/)NAME-vN, got {_MINARI}{dataset_id} ({exc})")
    try:
        path = get_dataset_path(dataset_id)
    except (OSError, ValueError) as exc:
        fail(f"{what}: expected a new Minari dataset id, got {dataset_id!r} ({exc})")
    if path.exists():
        fail(f"{what}: expected a new Minari dataset id, got {dataset_id!r} (it exists: {path})")


def _check_dataset_in(path: str, what: str) -> None:
    if path.startswith(_MINARI):
        return
    p = Path(path)
    if not p.exists():
        fail(f"{what}: expected a dataset file, got {path} (no such file)")
    if p.is_dir():
        fail(f"{what}: expected a dataset file, got the folder {path}")


def _positive(value: int | None, what: str) -> None:
    if value is not None and value < 1:
        fail(f"{what}: expected an integer >= 1, got {value}")


def _policy(spec: str) -> Any:
    if spec == "random":
        return "random"
    from ..errors import LstdmuError
    from ..policies.serialize import load_policy
    from ._policies import import_policy, is_entry_point

    if is_entry_point(spec):
        try:
            return import_policy(spec)
        except LstdmuError as exc:
            fail(f"--policy {exc}")

    try:
        return load_policy(spec)
    except FileNotFoundError as exc:
        fail(
            f"--policy: expected 'random' or a policy saved by save_policy, got {spec} "
            f"({exc.strerror}: {exc.filename})"
        )
    except LstdmuError as exc:
        fail(f"--policy: {exc}")
    except OSError as exc:
        fail(f"--policy: {describe_os_error(exc, spec)}")


def _make_env(
    env_id: str, num_envs: int, vectorization: Vectorization, max_episode_steps: int | None = None
) -> Any:
    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return make_env(env_id, "ENV_ID", num_envs, vectorization.value, **limit)


def _spaces(env: Any) -> tuple[Any, Any]:
    import gymnasium as gym

    if isinstance(env, gym.vector.VectorEnv):
        return env.single_observation_space, env.single_action_space
    return env.observation_space, env.action_space


def _check_policy_fits(policy: Any, env: Any, env_id: str, spec: str) -> None:
    """Run the policy once on an observation of the environment's space before collecting."""
    import gymnasium as gym

    from ..errors import LstdmuError
    from ..policies.base import Actor, act

    obs_space, action_space = _spaces(env)
    if not isinstance(action_space, gym.spaces.Discrete):
        fail(f"ENV_ID: expected an environment with a Discrete action space, got {action_space}")
    if isinstance(policy, str):
        return
    n = int(action_space.n)
    have = getattr(policy, "n_actions", None)
    if have is not None and int(have) != n:
        fail(
            f"--policy {spec}: expected a policy over the {n} actions of {env_id}, got one "
            f"over {have}"
        )
    space = copy.deepcopy(obs_space)
    space.seed(0)
    sample = np.asarray(space.sample())[None]
    try:
        actor = Actor(policy, n)  # a plain callable: for a batch or for one observation
        if actor.kind == "probe":
            actor(sample, np.random.default_rng(0))
        else:
            act(policy, sample, np.random.default_rng(0), n)
    except (LstdmuError, ValueError, TypeError, IndexError) as exc:
        fail(
            f"--policy {spec}: expected a policy for the observations of {env_id} (shape "
            f"{obs_space.shape}, {obs_space}), it fails on one: {exc}"
        )


def _progress_env(env: Any, advance: Any, count_episodes: bool) -> Any:
    """The environment with a step hook: ``advance(k)`` after each step, k transitions or ends."""
    import gymnasium as gym

    if not isinstance(env, gym.vector.VectorEnv):

        class Counted(gym.Wrapper):
            def step(self, action: Any) -> Any:
                out = super().step(action)
                ended = bool(out[2] or out[3])
                advance(int(ended) if count_episodes else 1)
                return out

        return Counted(env)

    class CountedVector(gym.vector.VectorWrapper):
        # NEXT_STEP autoreset: the step after an end only resets that sub-environment
        _resetting: np.ndarray | None = None

        def step(self, actions: Any) -> Any:
            out = super().step(actions)
            ended = np.asarray(out[2], dtype=bool) | np.asarray(out[3], dtype=bool)
            if count_episodes:
                advance(int(ended.sum()))
            else:
                skipped = 0 if self._resetting is None else int(self._resetting.sum())
                advance(len(ended) - skipped)
            mode = str(self.env.metadata.get("autoreset_mode", "NextStep"))
            self._resetting = ended if "next" in mode.lower() else None
            return out

    return CountedVector(env)


@app.command()
def collect(
    env_id: Annotated[str, typer.Argument(help="A Gymnasium id with a Discrete action space.")],
    out: Annotated[str, typer.Option(help="Output: .npz, .parquet or minari:DATASET_ID.")],
    policy: Annotated[
        str,
        typer.Option(
            help="'random', the path of a policy saved by save_policy, or module:function "
            "(a callable obs -> action, or a factory of a policy, called with no argument)."
        ),
    ] = "random",
    episodes: Annotated[int | None, typer.Option(help="Number of episodes to record.")] = None,
    transitions: Annotated[
        int | None, typer.Option(help="Number of transitions instead (the last episode is cut).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seeds the resets and the random actions.")] = 0,
    num_envs: Annotated[int, typer.Option(help="Sub-environments of a vector env.")] = 1,
    vectorization: Annotated[
        Vectorization, typer.Option(help="Vector env kind when --num-envs > 1.")
    ] = Vectorization.sync,
    max_episode_steps: Annotated[
        int | None, typer.Option(help="Time limit of an episode (truncated after it).")
    ] = None,
    reset_options: Annotated[
        str | None,
        typer.Option(help='JSON options for every reset, e.g. \'{"low": -1.2, "high": 0.5}\'.'),
    ] = None,
) -> None:
    """Record transitions from ENV_ID with a policy and save them to OUT (with a progress bar)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from .. import io as lio
    from ..errors import LstdmuError
    from ..interaction.collection import collect as run

    if episodes is not None and transitions is not None:
        fail(f"expected one of --episodes and --transitions, got both ({episodes}, {transitions})")
    _positive(episodes, "--episodes")
    _positive(transitions, "--transitions")
    _positive(num_envs, "--num-envs")
    _positive(max_episode_steps, "--max-episode-steps")
    options = None
    if reset_options is not None:
        try:
            options = loads_limited(reset_options, "--reset-options")
        except DataError as exc:
            why = str(exc).removeprefix("--reset-options: ")
            fail(f"--reset-options: expected a JSON object, got {reset_options!r:.80} ({why})")
        if not isinstance(options, dict):
            fail(f"--reset-options: expected a JSON object, got {reset_options!r}")
        if num_envs > 1:
            fail("--reset-options: expected --num-envs 1 (vector autoreset takes no options)")
    if seed < 0:
        fail(f"--seed: expected an integer >= 0, got {seed}")
    _check_dataset_out(out, "--out")
    if episodes is None and transitions is None:
        episodes = 10
    pol = _policy(policy)
    env = _make_env(env_id, num_envs, vectorization, max_episode_steps)
    try:
        _check_policy_fits(pol, env, env_id, policy)
        total, unit = (
            (episodes, "episodes") if episodes is not None else (transitions, "transitions")
        )
        progress = Progress(
            TextColumn(f"collecting {env_id}", markup=False),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(unit),
            TimeRemainingColumn(),
            console=errors,
        )
        task = progress.add_task("collect", total=total)

        def advance(k: int) -> None:
            if k:
                done = progress.tasks[0].completed
                progress.update(task, completed=min(total, done + k))

        counted = _progress_env(env, advance, episodes is not None)
        with progress:
            data = run(
                counted,
                pol,
                n_episodes=episodes,
                n_transitions=transitions,
                seed=seed,
                reset_options=options,
            )
        lio.save(data, out)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:  # the disk full, the file size limit, ...
        fail(describe_os_error(exc, out))
    finally:
        env.close()
    console.print(f"{data} -> {out}")


def _summary_table(title: str, s: dict[str, Any]) -> Table:
    table = Table(title=title, show_header=False)
    table.add_column("", style="bold")
    table.add_column("")
    lengths = s["episode_lengths"]
    n = s["n_transitions"]
    table.add_row("transitions", str(n))
    table.add_row("episodes", str(s["n_episodes"]))
    table.add_row(
        "episode length", f"min {lengths['min']}, mean {lengths['mean']:.2f}, max {lengths['max']}"
    )
    counts = s["action_counts"]
    table.add_row(
        "actions", ", ".join(f"{a}: {c} ({100 * c / n:.1f}%)" for a, c in enumerate(counts))
    )
    table.add_row("terminated", f"{s['terminated']} transitions")
    table.add_row("truncated", f"{s['truncated']} transitions")
    table.add_row("episodes cut", f"{s['cut']} (ending neither terminated nor truncated)")
    table.add_row("observations", f"shape {tuple(s['obs_shape'])}, {s['obs_dtype']}")
    if "states" in s:
        st = s["states"]
        of = f"{st['of']}{' (largest + 1)' if st['inferred'] else ''}"
        table.add_row(
            "state coverage",
            f"{st['distinct']} distinct states of {of} = {100 * st['distinct'] / st['of']:.1f}%",
        )
    else:
        lo = ", ".join(f"{v:.4g}" for v in s["obs_min"])
        hi = ", ".join(f"{v:.4g}" for v in s["obs_max"])
        table.add_row("obs range", f"min [{lo}]\nmax [{hi}]")
    table.add_row("rewards", f"sum {s['reward_sum']:.6g}" if s["has_rewards"] else "none")
    table.add_row("weights", "yes" if s["has_weights"] else "no")
    return table


@app.command()
def info(
    path: Annotated[str, typer.Argument(help="A .npz, .parquet or minari:DATASET_ID.")],
    n_states: Annotated[
        int | None, typer.Option(help="Size of a finite state space, for the coverage.")
    ] = None,
    chunk_size: Annotated[int, typer.Option(help="Transitions read at a time.")] = 1_000_000,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarise a dataset: transitions, episodes, lengths, actions, ends, coverage."""
    from .. import io as lio
    from ..errors import LstdmuError

    _positive(n_states, "--n-states")
    _positive(chunk_size, "--chunk-size")
    _check_dataset_in(path, "PATH")
    try:
        if path.startswith(_MINARI):
            source: Any = lio.load(path)
        else:
            source = lio.read_chunks(path, chunk_size)
        summary = lio.summarize(source, n_states=n_states)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(describe_os_error(exc, path))
    states = summary.get("states")
    if n_states is not None and states and not 0 <= states["min"] <= states["max"] < n_states:
        seen = (
            f"the largest state seen is {states['max']}"
            if states["max"] >= n_states
            else f"the data has state {states['min']} (largest state seen: {states['max']})"
        )
        fail(f"--n-states: expected more states than {path} has (0 .. N-1), got {n_states}: {seen}")
    if as_json:
        console.print_json(json.dumps(summary))
    else:
        console.print(_summary_table(path, summary))


@app.command()
def convert(
    source: Annotated[str, typer.Argument(help="Input: .npz, .parquet or minari:DATASET_ID.")],
    target: Annotated[str, typer.Argument(help="Output: .npz, .parquet or minari:DATASET_ID.")],
    chunk_size: Annotated[int, typer.Option(help="Transitions read at a time.")] = 1_000_000,
) -> None:
    """Convert a dataset between formats (Parquet output is streamed chunk by chunk)."""
    from .. import io as lio
    from ..errors import LstdmuError

    _positive(chunk_size, "--chunk-size")
    _check_dataset_in(source, "SOURCE")
    _check_dataset_out(target, "TARGET")
    try:
        if source.startswith(_MINARI):
            data: Any = lio.load(source)
        elif Path(target).suffix.lower() in (".parquet", ".pq"):
            data = lio.read_chunks(source, chunk_size)
        else:
            data = lio.load(source)
        lio.save(data, target)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(describe_os_error(exc, target))
    console.print(f"{source} -> {target}")


@app.command()
def clean(
    folder: Annotated[str, typer.Argument(help="A folder, searched with its sub-folders.")],
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Only list what would be removed.")
    ] = False,
) -> None:
    """Remove the temporary files that interrupted writes left under FOLDER.

    Every file lstdmu writes is first written to ``.NAME.<16 hex digits>.tmp``
    beside its target, then renamed over it; a killed write leaves that file
    behind (the next write to the same target removes it too). Files that a
    running writer still holds are kept.
    """
    from .._atomic import clean_temporary
    from ..errors import LstdmuError

    out = Path(folder)
    if not out.exists():
        fail(f"FOLDER: expected a folder, got {out} (no such folder)")
    if not out.is_dir():
        fail(f"FOLDER: expected a folder, got the file {out}")
    if not dry_run:
        check_output_dir(out, "FOLDER")
    try:
        found = clean_temporary(out, dry_run=dry_run)
    except LstdmuError as exc:
        fail(exc)
    except OSError as exc:
        fail(describe_os_error(exc, out))
    verb = "would remove" if dry_run else "removed"
    for path in found:
        console.print(f"{verb} {path}", highlight=False)
    console.print(f"{len(found)} temporary file(s) {verb}", highlight=False)
