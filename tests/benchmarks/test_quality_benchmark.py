"""Smoke test of the quality benchmark (``python -m benchmarks.quality``): one seed, the
smallest settings of two tasks (GridWorld, MountainCar); the results table's shape and
the expert beating random."""

from __future__ import annotations

import csv
import warnings
from dataclasses import replace

import numpy as np
import pytest
from benchmarks.quality import TASKS, report
from benchmarks.quality.methods import RULES, FastClone, abbeel_ng

from lstdmu.experiments.configs import PendulumExperiment
from lstdmu.experiments.pendulum import pendulum_features, run_data
from lstdmu.irl.bc import BehaviourCloning

SMOKE = ("gridworld", "mountaincar")
SMALLER = {"mountaincar": {"random_episodes": 10, "eval_episodes": 5}}


@pytest.fixture(scope="module")
def rows():
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in SMOKE:
            task = TASKS[name]
            out += task.run(replace(task.settings.quick(), **SMALLER.get(name, {})), 0)
    return out


def test_rows_are_long_form_with_every_method(rows):
    assert rows
    assert all(set(r) == set(report.COLUMNS) for r in rows)
    for name in SMOKE:
        mine = [r for r in rows if r["task"] == name]
        methods = {r["method"] for r in mine}
        # every rule of every estimator, the baselines, BC and the other algorithms
        want = {abbeel_ng(e, r) for e in ("lstd", "averager") for r in RULES}
        want |= {"expert", "random", "bc", "scirl", "csi", "mwal"}
        assert want <= methods | {r["method"] for r in mine if r["metric"] == "failed"}
        metric = TASKS[name].metric
        # one value per (setting, method) of the headline metric: one seed
        keys = [(r["setting"], r["method"]) for r in mine if r["metric"] == metric]
        assert len(keys) == len(set(keys))
        assert {r["seed"] for r in mine} == {0}
    assert "lpal" in {r["method"] for r in rows if r["task"] == "gridworld"}


def test_expert_beats_random(rows):
    for name in SMOKE:
        metric = TASKS[name].metric
        value = {r["method"]: r["value"] for r in rows if r["task"] == name
                 and r["metric"] == metric}  # fmt: skip
        assert value["expert"] > value["random"], name


def test_report_files(rows, tmp_path):
    path = tmp_path / "results.csv"
    report.write_csv(rows, path)
    with open(path, newline="") as fh:
        read = list(csv.DictReader(fh))
    assert len(read) == len(rows) and tuple(read[0]) == report.COLUMNS
    tasks = {n: TASKS[n] for n in SMOKE}
    md = report.write_report(report.read_csv(path), tasks, tmp_path, seeds=1, seconds=1.0,
                             command="test")  # fmt: skip
    text = md.read_text()
    for name in SMOKE:
        assert f"### {name}" in text
    assert "## Targets" in text and "## When to use which" in text
    assert report.figures(report.Table(rows), tasks, tmp_path)[0].exists()


def test_bootstrap_ci_brackets_the_mean():
    v = np.array([0.0, 1.0, 1.0, 0.0, 1.0])
    lo, hi = report.bootstrap_ci(v)
    assert lo <= v.mean() <= hi and 0.0 <= lo < hi <= 1.0
    assert report.bootstrap_ci(np.ones(4)) == (1.0, 1.0)


def test_fast_clone_acts_as_the_clone():
    cfg = PendulumExperiment(suboptimal_samples=(500,))
    phi, _ = pendulum_features()
    d_e, walks, _ = run_data(cfg, 0, 0)
    clone = BehaviourCloning(phi).fit(d_e).policy_
    obs = walks.observations[:500]
    np.testing.assert_array_equal(FastClone(clone)(obs), clone(obs))


# ----------------------------------------------------------------------------- transfer (issue 18)
TRANSFER_SMOKE = ("transfer-grid", "transfer-pendulum-reversed", "transfer-mountaincar-reversed")
TRANSFER_SMALLER = {
    "transfer-pendulum-reversed": {"target_n": 300, "expert_transitions": 1000},
    "transfer-mountaincar-reversed": {"base": {"random_episodes": 10, "eval_episodes": 5}},
}


def _tiny(name):
    task = TASKS[name]
    settings = task.settings.quick()
    opts = dict(TRANSFER_SMALLER.get(name, {}))
    if "base" in opts:
        opts["base"] = replace(settings.base, **opts["base"])
    return replace(settings, **opts)


@pytest.fixture(scope="module")
def transfer_rows():
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in TRANSFER_SMOKE:
            out += TASKS[name].run(_tiny(name), 0)
    return out


def test_transfer_tasks_give_every_row(transfer_rows):
    from benchmarks.quality import BREAKS

    for name in TRANSFER_SMOKE:
        assert TASKS[name].change == BREAKS
        mine = [r for r in transfer_rows if r["task"] == name]
        methods = {r["method"] for r in mine}
        want = {"expert", "random", "bc carried over", "reward:true", "reward:scirl",
                "reward:csi", "reward:mwal", "expert (source) carried over"}  # fmt: skip
        want |= {f"reward:{e}:{r}" for e in ("lstd", "averager") for r in RULES if r != "mixture"}
        assert want <= methods, (name, want - methods)
        metric = TASKS[name].metric
        keys = [r["method"] for r in mine if r["metric"] == metric]
        assert len(keys) == len(set(keys)) and {r["seed"] for r in mine} == {0}
        value = {r["method"]: r["value"] for r in mine if r["metric"] == metric}
        if name != "transfer-pendulum-reversed":  # there the target's expert is LSPI's, tiny
            # the source's expert does the wrong thing on the target: below the target's
            assert value["expert (source) carried over"] < value["expert"], name
    assert "reward:lpal" in {r["method"] for r in transfer_rows if r["task"] == "transfer-grid"}


def test_transfer_report_section(transfer_rows, tmp_path):
    tasks = {n: TASKS[n] for n in TRANSFER_SMOKE}
    text = report.write_report(transfer_rows, tasks, tmp_path, seeds=1, seconds=1.0,
                               command="test").read_text()  # fmt: skip
    assert "## Transfer: the reward re-solved against BC carried over" in text
    for name in TRANSFER_SMOKE:
        assert f"### decomposition: {name} (" in text
    assert "| target (issue 18) |" in text


def test_share_and_decomposition_by_hand():
    rows = [dict(task="t", setting="s", method=m, seed=0, metric="v", value=v, note="")
            for m, v in (("expert", 10.0), ("random", 0.0), ("reward:true", 8.0),
                         ("reward:a", 6.0), ("bc carried over", 1.0))]  # fmt: skip
    tab = report.Table(rows)
    assert report.share(tab, "t", "s", "reward:a", "v") == pytest.approx(0.6)
    # gap 40% = solver 20% (expert - true) + reward 20% (true - learnt)
    assert 1 - report.share(tab, "t", "s", "reward:true", "v") == pytest.approx(0.2)


def test_reversed_actions_swap_the_pushes():
    from benchmarks.quality import control

    s = control.MountainCarSettings()
    plain, rev = control.make_env(s), control.make_env(s, reversed_actions=True)
    for a, b in ((0, 2), (1, 1), (2, 0)):
        plain.reset(seed=3)
        rev.reset(seed=3)
        np.testing.assert_array_equal(rev.step(a)[0], plain.step(b)[0])
    pol = control.reversed_policy(control.mountaincar_expert, 3)
    obs = np.array([[-0.5, 0.01], [-0.5, -0.01]])
    np.testing.assert_array_equal(pol(obs), 2 - control.mountaincar_expert(obs))


def test_merge_keeps_the_other_tasks_rows(tmp_path, monkeypatch):
    import json

    from benchmarks.quality.__main__ import main

    task = TASKS["transfer-grid"]  # the jobs run in this process (--jobs 1): tiny settings
    tiny = replace(task.settings, expert_episodes=1, random_walks=60, irl_max_iter=1, mwal_iter=1)
    monkeypatch.setitem(TASKS, "transfer-grid", replace(task, settings=tiny))
    other = [dict(task="gridworld", setting="expert_episodes=1", method="expert", seed=0,
                  metric="value", value=0.4, note="")]  # fmt: skip
    report.write_csv(other, tmp_path / "results.csv")
    (tmp_path / "run.json").write_text(json.dumps(
        {"command": "earlier", "seeds": 1, "seconds": 5.0, "timing": {"gridworld": 5.0},
         "tasks": ["gridworld"]}))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["--tasks", "transfer-grid", "--seeds", "1", "--jobs", "1", "--merge",
                     "--out", str(tmp_path)]) == 0  # fmt: skip
    rows = report.read_csv(tmp_path / "results.csv")
    assert {r["task"] for r in rows} == {"gridworld", "transfer-grid"}
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["tasks"] == ["gridworld", "transfer-grid"] and "earlier" in run["command"]
    assert main(["--tasks", "transfer-grid", "--seeds", "2", "--merge", "--out",
                 str(tmp_path)]) == 2  # fmt: skip


def test_pendulum_rows_have_the_solver_reward_decomposition(tmp_path):
    # issue 21: the true reward re-solved by LSPI and FQI on the same batch, and the
    # default's reward by FQI, beside the methods; the report splits the gap with them
    task = TASKS["pendulum"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = task.run(task.settings.quick(), 0)
    got = {(r["method"], r["metric"]) for r in rows}
    for m in ("reward:true", "reward:true:fqi", "abbeel-ng:averager:agreement+fqi"):
        assert (m, "success") in got and (m, "steps") in got, m
    assert all(0.0 <= r["value"] <= 1.0 for r in rows if r["metric"] == "success")
    path = tmp_path / "results.csv"
    report.write_csv(rows, path)
    md = report.write_report(report.read_csv(path), {"pendulum": task}, tmp_path, seeds=1,
                             seconds=1.0, command="test").read_text()  # fmt: skip
    assert "## Solver and reward on the standard tasks (issue 21)" in md
    assert "| pendulum | N=500,expert_steps=100 |" in md
