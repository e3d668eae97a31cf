"""Mountain car: the batched simulator against Gymnasium's MountainCar-v0, the batched
evaluation against a plain loop, Fig. 6 through ``reproduce`` and its verdicts."""

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import lstdmu
from lstdmu import experiments as ex
from lstdmu.envs import MOUNTAINCAR_ID, MountainCarEnv, register_envs
from lstdmu.envs.mountaincar import HIGH, LOW
from lstdmu.experiments.mountaincar import (
    PUBLISHED,
    VARIANTS,
    MemoRBF,
    MountainCarExperiment,
    claim_m10,
    claim_m100,
    claim_m1000,
    expert_policy,
    first_transitions,
    mountaincar_features,
    mountaincar_run,
    row_verdict,
    run_data,
    steps_to_goal,
)
from lstdmu.experiments.report import Summary, claims
from lstdmu.experiments.reproduce import build_tasks, rebuild_report, reproduce
from lstdmu.experiments.sweep import read_table
from lstdmu.policies import ConstantPolicy, GreedyPolicy

SMALL = MountainCarExperiment(
    expert_samples=(10, 100),
    runs=2,
    batch_episodes=200,
    irl_max_iter=3,
    eval_starts=3,
    max_steps=150,
    runs_per_task=2,
)


# ---------------------------------------------------------------- the simulator
def _gym_step(env, state, action):
    env.unwrapped.state = np.array(state, dtype=np.float64)
    # the bare environment: its TimeLimit wrapper would truncate the 200th call
    obs, reward, terminated, truncated, _ = env.unwrapped.step(int(action))
    return np.array(env.unwrapped.state, dtype=np.float64), obs, reward, terminated, truncated


def test_step_batch_is_gymnasium_mountaincar_step_for_step():
    """Random states over the whole box (and the walls, the goal line), random actions:
    the same next state (float64, bit for bit), reward and termination as Gymnasium."""
    rng = np.random.default_rng(0)
    states = rng.uniform(LOW, HIGH, size=(3000, 2))
    states[:200, 0] = -1.2  # at the left wall, both velocity signs
    states[200:400, 0] = rng.uniform(0.45, 0.5, 200)  # just below the goal
    states[400:500] = [[0.5, 0.0], [0.499, 0.001], [-1.2, -0.07], [0.6, 0.07], [-0.52, 0.0]] * 20
    actions = rng.integers(3, size=len(states))
    ref = gym.make("MountainCar-v0")
    ref.reset(seed=0)
    nxt, rew, term = MountainCarEnv().step_batch(states, actions, rng)
    for i, (s, a) in enumerate(zip(states, actions, strict=True)):
        want, obs32, r, te, tr = _gym_step(ref, s, a)
        assert np.array_equal(nxt[i], want), (i, s, a, nxt[i], want)
        assert np.array_equal(nxt[i].astype(np.float32), obs32)
        assert (rew[i], bool(term[i]), tr) == (r, te, False)


def test_episodes_follow_gymnasium_from_its_own_reset():
    """Whole episodes: Gymnasium's reset state, then our step only; 200 steps each."""
    ref = gym.make("MountainCar-v0")
    env = MountainCarEnv()
    rng = np.random.default_rng(1)
    for seed in range(5):
        ref.reset(seed=seed)
        state = np.array(ref.unwrapped.state, dtype=np.float64)
        for _ in range(200):
            a = int(rng.integers(3)) if seed % 2 else int(expert_policy(state[None])[0])
            _, _, ref_term, ref_trunc, _ = ref.step(a)
            nxt, _, term = env.step_batch(state[None], np.array([a]))
            assert np.array_equal(nxt[0], np.asarray(ref.unwrapped.state, dtype=np.float64))
            assert bool(term[0]) == ref_term
            state = nxt[0]
            if ref_term or ref_trunc:
                break


def test_gymnasium_registration_and_start_box():
    register_envs()
    env = gym.make(MOUNTAINCAR_ID, start_low=(-1.2, -0.07), start_high=(-0.9, 0.0))
    obs, _ = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    assert np.array_equal(obs, again) and obs.dtype == np.float64
    assert -1.2 <= obs[0] <= -0.9 and -0.07 <= obs[1] <= 0.0
    assert env.spec.max_episode_steps == 200
    starts = MountainCarEnv(start_low=LOW, start_high=(0.5, 0.07)).reset_batch(
        500, np.random.default_rng(0)
    )
    assert starts.shape == (500, 2) and starts[:, 0].max() < 0.5
    default = MountainCarEnv().reset_batch(100, np.random.default_rng(0))
    assert np.all(default[:, 1] == 0) and np.all((default[:, 0] >= -0.6) & (default[:, 0] <= -0.4))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"start_low": (-1.2, -0.07)}, "together"),
        ({"start_low": (-1.3, 0.0), "start_high": (-1.0, 0.0)}, "within the state bounds"),
        ({"start_low": (0.0, 0.0), "start_high": (-0.5, 0.0)}, "start_low <= start_high"),
        ({"start_low": (0.0,), "start_high": (0.1,)}, "shape"),
    ],
)
def test_bad_start_box_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MountainCarEnv(**kwargs)


def test_bad_actions_are_refused():
    env = MountainCarEnv()
    obs = np.zeros((2, 2))
    with pytest.raises(ValueError, match=r"in \{0, 1, 2\}, got \[3\]"):
        env.step_batch(obs, np.array([0, 3]))
    with pytest.raises(ValueError, match="integers"):
        env.step_batch(obs, np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step_batch(obs, np.array([0]))
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        env.step_batch(np.zeros(2), np.array([0]))


# ---------------------------------------------------------------- evaluation
def _steps_loop(policy, start, max_steps):
    env, s = MountainCarEnv(), np.array(start, dtype=np.float64)
    for t in range(max_steps):
        s, _, term = env.step_batch(s[None], np.asarray(policy(s[None])).reshape(1))
        s = s[0]
        if term[0]:
            return t + 1
    return max_steps


def test_steps_to_goal_matches_a_plain_loop():
    """Greedy policies (one bank), a callable and a constant policy, each from its own
    start states, against one episode at a time."""
    _, sa = mountaincar_features(7, 0.1)
    rng = np.random.default_rng(0)
    policies = [GreedyPolicy(rng.normal(size=sa.n_features), sa) for _ in range(3)]
    policies += [expert_policy, ConstantPolicy(2, 3), GreedyPolicy(np.zeros(sa.n_features), sa)]
    starts = rng.uniform(LOW, (0.5, 0.07), size=(len(policies), 4, 2))
    got = steps_to_goal(policies, starts, max_steps=120)
    want = [[_steps_loop(p, s, 120) for s in ss] for p, ss in zip(policies, starts, strict=True)]
    assert got.tolist() == want
    assert got[3].max() < 120  # the expert reaches the goal
    same = steps_to_goal(policies[:2], starts[0], max_steps=120)
    assert same.tolist() == [want[0], [_steps_loop(policies[1], s, 120) for s in starts[0]]]


@given(st.integers(1500, 3000), st.integers(0, 2**31 - 1))
def test_memo_rbf_gives_the_rbf_features(n, seed):
    """Cached (from 2048 rows) or not, the same bits; a changed array is recomputed, and
    callers get copies."""
    ref = lstdmu.features.RBF.from_bounds(LOW, HIGH, 7, sigma=0.1 * (HIGH - LOW))
    memo = MemoRBF(ref.centers, ref.sigma)
    x = np.random.default_rng(seed).uniform(LOW, HIGH, size=(n, 2))
    first = memo(x)
    assert len(memo.__dict__.get("_memo", [])) == (n >= MemoRBF.min_rows)
    first[:] = -1.0  # a caller's write does not reach the cache
    assert np.array_equal(memo(x), ref(x))
    x[0] += 0.01
    assert np.array_equal(memo(x), ref(x))


# ---------------------------------------------------------------- the runs
def test_run_data_follow_the_protocol():
    episodes, batch, starts = run_data(SMALL, 0, 0)
    assert len(episodes) >= max(SMALL.expert_samples)
    first = episodes.observations[episodes.episode_starts]
    assert np.all((first[:, 0] >= -1.2) & (first[:, 0] <= -0.9))
    assert np.all((first[:, 1] >= -0.07) & (first[:, 1] <= 0.0))
    assert np.array_equal(episodes.actions, expert_policy(episodes.observations))
    assert episodes.terminations.sum() == episodes.episode_starts.sum()  # all reach the goal
    assert batch.episode_starts.sum() == SMALL.batch_episodes
    assert np.diff(np.flatnonzero(np.r_[batch.episode_starts, True])).max() <= SMALL.batch_length
    assert starts.shape == (SMALL.eval_starts, 2) and starts[:, 0].max() < 0.5
    d = first_transitions(episodes, 10)
    assert len(d) == 10 and d.truncations[-1] and not d.truncations[:-1].any()
    with pytest.raises(lstdmu.DataError, match="expert samples"):
        first_transitions(episodes, len(episodes) + 1)


def test_runs_do_not_depend_on_their_grouping():
    """A run's rows are the same in a task of one run and in a task of two."""
    cfg = SMALL.task_dict()
    both = mountaincar_run({"config": cfg, "x": 10, "runs": [0, 1], "base_seed": 5}, 1)
    one = mountaincar_run({"config": cfg, "x": 10, "runs": [1], "base_seed": 5}, 2)
    assert [r for r in both if r["run"] == 1] == one
    assert {r["variant"] for r in one} == set(VARIANTS)
    expert = [r["value"] for r in one if r["variant"] == "expert" and r["metric"] == "reached"]
    assert expert == [1.0]


def test_fig6_through_reproduce_and_report(tmp_path):
    report = reproduce(["fig6"], tmp_path, progress=False, configs={"mountaincar": SMALL})
    assert (tmp_path / "fig6.png").stat().st_size > 1000 and (tmp_path / "fig6.pdf").exists()
    rows = read_table(tmp_path / "results.csv")
    assert {r["figure"] for r in rows} == {"fig6"}
    assert {r["variant"] for r in rows} == set(VARIANTS)
    steps = [r for r in rows if r["metric"] == "steps"]
    assert len(steps) == len(VARIANTS) * len(SMALL.expert_samples) * SMALL.runs
    assert all(1 <= r["value"] <= SMALL.max_steps for r in steps)
    text = report.read_text()
    assert "| M10:" in text and "| M100:" in text and "| M1000:" not in text
    assert "### fig6: mean steps to the goal" in text and "SCIRL (LSTD-mu)" in text
    meta = json.loads((tmp_path / "config.json").read_text())
    assert meta["mountaincar"]["expert_samples"] == [10, 100]
    before = text
    assert rebuild_report(tmp_path).read_text() == before


def test_fig6_tasks_leave_the_other_figures_alone():
    tasks = build_tasks(["fig6"], configs={"mountaincar": SMALL})
    assert len(tasks) == len(SMALL.expert_samples) and all(
        t.key.startswith("mountaincar/") for t in tasks
    )
    paper = build_tasks(["fig1", "fig2", "fig3", "fig4", "fig5"])
    assert not any(t.key.startswith("mountaincar") for t in paper)


# ---------------------------------------------------------------- verdicts
def _rows(values: dict[int, dict[str, list[float]]]) -> list[dict]:
    out = []
    for x, by_variant in values.items():
        for v, vals in by_variant.items():
            for run, val in enumerate(vals):
                out.append(
                    {"figure": "fig6", "variant": v, "x": x, "run": run, "seed": 0,
                     "metric": "steps", "value": val}
                )  # fmt: skip
    return out


def test_row_verdict():
    pub = {"csi": 100.0, "expert": 50.0}
    assert row_verdict({"csi": 109.0, "expert": 40.0}, pub, 0.1) == (
        "matched or beaten",
        {"csi": "matched or beaten", "expert": "matched or beaten"},
    )
    verdict, per = row_verdict({"csi": 130.0, "expert": 50.0}, pub, 0.1)
    assert verdict == "short by 30.0 steps (CSI)" and per["csi"] == "short by 30.0"
    verdict, per = row_verdict({"csi": 130.0, "expert": float("nan")}, pub, 0.5)
    assert per == {"csi": "matched or beaten", "expert": "not measured"}
    assert verdict == "short by expert (not measured)"


def test_claims_on_hand_made_summaries():
    pub10 = PUBLISHED[10]
    good = {v: [p - 5, p + 5] for v, p in pub10.items()}  # mean = published
    bad = dict(good, scirl=[pub10["scirl"] + 40, pub10["scirl"] + 60])  # short by 50
    s = Summary(_rows({10: good}))
    c = claim_m10(s, MountainCarExperiment())
    assert c.id == "M10" and c.verdict == "matched or beaten" and c.figure == "fig6"
    assert "CSI 157.8 (published 157.8)" in c.numbers and "2 runs" in c.numbers
    assert claim_m100(s, MountainCarExperiment()) is None
    assert claim_m1000(s, MountainCarExperiment()) is None
    c = claim_m10(Summary(_rows({10: bad})), MountainCarExperiment())
    assert c.verdict == "short by 50.0 steps (SCIRL (LSTD-mu))"
    loose = MountainCarExperiment(match_tolerance=0.25)  # 231.7 * 1.25 > 281.7
    assert claim_m10(Summary(_rows({10: bad})), loose).verdict == "matched or beaten"
    # a method not run at all: not measured, never matched
    partial = {v: vals for v, vals in good.items() if v != "classification"}
    assert "classification (not measured)" in claim_m10(
        Summary(_rows({10: partial})), MountainCarExperiment()
    ).verdict
    # through the report's claims, with the tolerance from the configs
    found = {c["id"]: c for c in claims(_rows({10: bad}), {"mountaincar": loose.to_dict()})}
    assert found["M10"]["verdict"] == "matched or beaten"


def test_config_round_trip_and_report_fields():
    cfg = MountainCarExperiment(runs=3, rbf_width=0.2)
    assert MountainCarExperiment.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert "match_tolerance" in cfg.to_dict() and "match_tolerance" not in cfg.task_dict()
    assert ex.registered()["mountaincar"].config_type is MountainCarExperiment
    assert dataclasses.replace(cfg, match_tolerance=0.5).task_dict() == cfg.task_dict()
    with pytest.raises(lstdmu.DataError, match="rbf_width"):
        mountaincar_features(7, 0.0)
