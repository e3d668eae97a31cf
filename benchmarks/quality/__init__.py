"""The quality benchmark: every method on every task, many seeds (issue 9).

``python -m benchmarks.quality [--seeds N] [--tasks a,b] [--out docs/quality]``

One module per task family (:mod:`.gridworld`, :mod:`.pendulum`, :mod:`.control`,
:mod:`.transfer`), each task with one documented settings dataclass; the methods in
:mod:`.methods`; the report, CSV and figures in :mod:`.report`. ``TASKS`` names every
task: its settings, its run function ``run(settings, seed) -> rows``, its headline
metric and the reading of that metric.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from . import control, gridworld, pendulum, transfer


@dataclass(frozen=True)
class Task:
    """A task of the benchmark.

    ``metric``: the headline metric (higher is better); ``x``: the setting key of the
    figures' x axis (None: no curve); ``description``: one line for the report;
    ``change``: for a transfer task, :data:`BREAKS` or :data:`STILL_WORK` (the report's
    transfer section).
    """

    name: str
    settings: Any
    run: Callable[[Any, int], list[dict[str, Any]]]
    metric: str
    description: str
    x: str | None = None
    family: str = ""
    change: str = ""


BREAKS = "breaks the expert's actions"
STILL_WORK = "the old actions still work"


TASKS: dict[str, Task] = {
    t.name: t
    for t in [
        Task("gridworld", gridworld.GridWorldSettings(), gridworld.run, "value",
             "5x5 GridWorld, exact value V(s0) of the true reward (expert 0.400)",
             x="expert_episodes", family="standard"),
        Task("pendulum", pendulum.PendulumSettings(), pendulum.run, "success",
             "inverted pendulum, share of seeds whose policy balances 3000 steps in every "
             "test episode", x="expert_steps", family="standard"),
        Task("cartpole", control.CartPoleSettings(), partial(control.run, task="cartpole"),
             "return", "CartPole-v1, mean return (at most 500)", x="expert_episodes",
             family="standard"),
        Task("mountaincar", control.MountainCarSettings(),
             partial(control.run, task="mountaincar"), "return",
             "MountainCar-v0, mean return (-steps to the goal, -200 if not reached)",
             x="expert_episodes", family="standard"),
        Task("acrobot", control.AcrobotSettings(), partial(control.run, task="acrobot"),
             "return", "Acrobot-v1, mean return (-steps to swing up, -500 if not)",
             x="expert_episodes", family="standard"),
        Task("transfer-pendulum", transfer.PendulumTransferSettings(), transfer.run_pendulum,
             "success", "pendulum learnt with a 50 N motor, run with 25 N: success share",
             family="transfer", change=STILL_WORK),
        Task("transfer-pendulum-reversed",
             transfer.PendulumTransferSettings(target={"force_magnitude": -50.0}),
             partial(transfer.run_pendulum, task="transfer-pendulum-reversed"), "success",
             "pendulum learnt with forces -50, 0, +50 N, run with +50, 0, -50 N (the motor "
             "reversed): success share", family="transfer", change=BREAKS),
        Task("transfer-grid", transfer.GridTransferSettings(), transfer.run_grid, "value",
             "7x7 GridWorld, 10% slip, a wall down the middle column whose gap moves from the "
             "top row to the bottom: exact value V(s0) on the target", family="transfer",
             change=BREAKS),
        Task("transfer-mountaincar-reversed",
             transfer.MountainCarTransferSettings(target={"reversed_actions": True}),
             partial(transfer.run_gym, task="transfer-mountaincar-reversed"), "return",
             "MountainCar with its pushes swapped (0 <-> 2): mean return", family="transfer",
             change=BREAKS),
        Task("transfer-cartpole", transfer.CartPoleTransferSettings(),
             partial(transfer.run_gym, task="transfer-cartpole"), "return",
             "CartPole learnt with pole half-length 0.5, run with 0.1: mean return",
             family="transfer", change=STILL_WORK),
        Task("transfer-mountaincar", transfer.MountainCarTransferSettings(),
             partial(transfer.run_gym, task="transfer-mountaincar"), "return",
             "MountainCar learnt with force 0.001, run with 0.0008: mean return",
             family="transfer", change=STILL_WORK),
        Task("noisy-expert", transfer.NoisyExpertSettings(), transfer.run_noisy, "success",
             "pendulum, expert data with 30% random actions (outside BC's model class)",
             family="transfer"),
    ]
}  # fmt: skip
