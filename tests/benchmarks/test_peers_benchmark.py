"""``benchmarks.peers`` in the project's env (numpy only, no torch, no peers' venv): the
export's npz round trip, the array layout given to imitation's ``Transitions`` and
d3rlpy's ``MDPDataset``, the CLI's refusals and the quality report's peer rows."""

from __future__ import annotations

import json

import numpy as np
import pytest
from benchmarks.peers import convert
from benchmarks.peers.__main__ import main
from benchmarks.quality import TASKS, report
from benchmarks.quality.methods import DEFAULT_METHOD
from hypothesis import given, settings
from hypothesis import strategies as st


def toy_batch() -> dict:
    """Two expert episodes (3 rows ending terminated, 2 rows truncated) and one random
    episode of 2 rows cut by the batch (neither flag): observations chain within each."""
    obs = np.arange(14, dtype=np.float64).reshape(7, 2)
    nxt = obs + 2.0
    nxt[2], nxt[4], nxt[6] = [-1, -1], [-2, -2], [-3, -3]  # each episode's own last next
    return {
        "observations": obs, "actions": np.array([0, 1, 0, 1, 1, 0, 1]),
        "next_observations": nxt,
        "terminals": np.array([0, 0, 1, 0, 0, 0, 0], dtype=bool),
        "truncations": np.array([0, 0, 0, 0, 1, 0, 0], dtype=bool),
        "rewards": np.arange(7, dtype=np.float64),
        "episode_starts": np.array([1, 0, 0, 1, 0, 1, 0], dtype=bool),
        "is_expert": np.array([1, 1, 1, 1, 1, 0, 0], dtype=bool),
        "eval_seeds": np.array([11, 12], dtype=np.int64),
        "eval_start_observations": np.zeros((2, 2)),
        "task": "cartpole", "env_id": "CartPole-v1", "success": "truncated", "seed": 3,
        "expert_episodes": 2, "eval_seed": 99,
    }  # fmt: skip


def test_npz_round_trip_without_pickles(tmp_path):
    b = toy_batch()
    path = tmp_path / convert.file_name("cartpole", 3, 2)
    convert.save_batch(path, b)
    with np.load(path, allow_pickle=False) as z:  # no object array inside
        assert sorted(z.files) == sorted(convert.FIELDS)
        assert all(z[k].dtype != object for k in z.files)
    back = convert.load_batch(path)
    for k in convert.ARRAYS:
        np.testing.assert_array_equal(back[k], b[k])
        assert back[k].dtype == np.asarray(b[k]).dtype
    assert (back["task"], back["seed"], back["expert_episodes"], back["eval_seed"]) == (
        "cartpole", 3, 2, 99)  # fmt: skip
    assert isinstance(back["seed"], int) and isinstance(back["env_id"], str)


def test_check_batch_names_what_is_wrong():
    b = toy_batch()
    with pytest.raises(convert.ExportError, match="terminals: expected booleans, got dtype"):
        convert.check_batch({**b, "terminals": b["terminals"].astype(float)})
    with pytest.raises(convert.ExportError, match="actions: expected 7 rows"):
        convert.check_batch({**b, "actions": b["actions"][:3]})
    with pytest.raises(convert.ExportError, match="rewards"):
        convert.check_batch({k: v for k, v in b.items() if k != "rewards"})


def test_imitation_transitions_layout():
    kw = convert.imitation_transitions(toy_batch())
    assert list(kw) == ["obs", "acts", "infos", "next_obs", "dones"]
    np.testing.assert_array_equal(kw["obs"], np.arange(10).reshape(5, 2))  # D_E's 5 rows
    assert kw["obs"].dtype == np.float32 and kw["next_obs"].dtype == np.float32
    np.testing.assert_array_equal(kw["acts"], [0, 1, 0, 1, 1])
    assert kw["acts"].dtype == np.int64
    np.testing.assert_array_equal(kw["next_obs"][2], [-1, -1])
    np.testing.assert_array_equal(kw["dones"], [False, False, True, False, True])
    assert kw["infos"].dtype == object and kw["infos"].shape == (5,)
    assert all(i == {} for i in kw["infos"]) and kw["infos"][0] is not kw["infos"][1]
    every = convert.imitation_transitions(toy_batch(), expert_only=False)
    assert len(every["obs"]) == 7 and every["dones"][-1]  # the batch's cut episode ends


def d3rlpy_transitions(kw: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The transitions d3rlpy 2.6 draws from ``MDPDataset(**kw)``, by its rules written in
    numpy (``EpisodeGenerator``: an episode ends on a terminal or timeout flag;
    ``Episode.transition_count``: all its rows if terminated, else all but the last;
    ``BasicTransitionPicker``: the next row's observation, zeros after a terminal)."""
    flags = np.flatnonzero((kw["terminals"] > 0) | (kw["timeouts"] > 0))
    assert not np.any((kw["terminals"] > 0) & (kw["timeouts"] > 0))  # d3rlpy asserts it
    out: dict[str, list] = {k: [] for k in ("obs", "acts", "rews", "next_obs", "terminal")}
    start = 0
    for end in flags + 1:
        terminated = bool(kw["terminals"][end - 1])
        for i in range(start, end if terminated else end - 1):
            last = terminated and i == end - 1
            out["obs"].append(kw["observations"][i])
            out["acts"].append(kw["actions"][i])
            out["rews"].append(kw["rewards"][i])
            nxt = kw["observations"][i + 1] if not last else np.zeros_like(kw["observations"][i])
            out["next_obs"].append(nxt)
            out["terminal"].append(last)
        start = end
    assert start == len(kw["observations"]), "rows after the last flag: d3rlpy drops them"
    return {k: np.array(v) for k, v in out.items()}


def assert_same_transitions(kw: dict[str, np.ndarray], batch: dict, rows: np.ndarray) -> None:
    got = d3rlpy_transitions(kw)
    term = batch["terminals"][rows]
    np.testing.assert_array_equal(got["obs"], batch["observations"][rows].astype(np.float32))
    np.testing.assert_array_equal(got["acts"], batch["actions"][rows])
    np.testing.assert_array_equal(got["rews"], batch["rewards"][rows].astype(np.float32))
    np.testing.assert_array_equal(got["terminal"], term)
    np.testing.assert_array_equal(
        got["next_obs"][~term], batch["next_observations"][rows][~term].astype(np.float32)
    )


def test_d3rlpy_dataset_layout():
    kw = convert.d3rlpy_dataset(toy_batch(), expert_only=False)
    assert list(kw) == ["observations", "actions", "rewards", "terminals", "timeouts"]
    # the truncated episode (rows 3-4) and the one cut by the batch (rows 5-6) each get
    # their last next observation as a row of their own, flagged as a timeout
    obs = np.arange(14).reshape(7, 2)
    np.testing.assert_array_equal(kw["observations"],
                                  [*obs[:5], [-2, -2], *obs[5:], [-3, -3]])  # fmt: skip
    np.testing.assert_array_equal(kw["actions"], [0, 1, 0, 1, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(kw["rewards"], [0, 1, 2, 3, 4, 0, 5, 6, 0])
    np.testing.assert_array_equal(kw["terminals"], [0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(kw["timeouts"], [0, 0, 0, 0, 0, 1, 0, 0, 1])
    assert {kw[k].dtype for k in ("observations", "rewards", "terminals", "timeouts")} == {
        np.dtype(np.float32)}  # fmt: skip
    assert kw["actions"].dtype == np.int64
    assert_same_transitions(kw, toy_batch(), np.ones(7, dtype=bool))
    expert = convert.d3rlpy_dataset(toy_batch(), expert_only=True)
    np.testing.assert_array_equal(expert["terminals"], [0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(expert["timeouts"], [0, 0, 0, 0, 0, 1])
    assert_same_transitions(expert, toy_batch(), toy_batch()["is_expert"])


@st.composite
def episode_batches(draw) -> dict:
    """Episodes of 1-5 rows ending terminated, truncated or cut (neither flag), chained
    observations; the first ``k`` episodes are ``D_E``."""
    lengths = draw(st.lists(st.integers(1, 5), min_size=1, max_size=6))
    kinds = draw(st.lists(st.sampled_from("TUC"), min_size=len(lengths),
                          max_size=len(lengths)))  # fmt: skip
    k = draw(st.integers(1, len(lengths)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    obs, nxt, term, trunc, starts, expert = [], [], [], [], [], []
    for e, (n, kind) in enumerate(zip(lengths, kinds, strict=True)):
        path = rng.normal(size=(n + 1, 3))
        obs += list(path[:-1])
        nxt += list(path[1:])
        term += [False] * (n - 1) + [kind == "T"]
        trunc += [False] * (n - 1) + [kind == "U"]
        starts += [True] + [False] * (n - 1)
        expert += [e < k] * n
    m = len(obs)
    return {**toy_batch(), "observations": np.array(obs), "next_observations": np.array(nxt),
            "actions": rng.integers(0, 3, m), "rewards": rng.normal(size=m),
            "terminals": np.array(term), "truncations": np.array(trunc),
            "episode_starts": np.array(starts), "is_expert": np.array(expert)}  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(batch=episode_batches(), expert_only=st.booleans())
def test_d3rlpy_yields_exactly_the_batch_transitions(batch, expert_only):
    rows = batch["is_expert"] if expert_only else np.ones(len(batch["is_expert"]), dtype=bool)
    kw = convert.d3rlpy_dataset(batch, expert_only=expert_only)
    n_pad = int((convert.episode_ends(batch) & ~batch["terminals"])[rows].sum())
    assert len(kw["observations"]) == int(rows.sum()) + n_pad
    assert_same_transitions(kw, batch, rows)
    it = convert.imitation_transitions(batch, expert_only=expert_only)
    np.testing.assert_array_equal(it["obs"], batch["observations"][rows].astype(np.float32))
    np.testing.assert_array_equal(it["next_obs"],
                                  batch["next_observations"][rows].astype(np.float32))  # fmt: skip
    np.testing.assert_array_equal(it["acts"], batch["actions"][rows])
    np.testing.assert_array_equal(it["dones"], convert.episode_ends(batch)[rows])


def test_d3rlpy_dataset_refuses_a_termination_inside_an_episode():
    b = toy_batch()
    b["terminals"][1] = True
    with pytest.raises(convert.ExportError, match="row 1: expected a termination on an"):
        convert.d3rlpy_dataset(b, expert_only=True)


def test_d3rlpy_dataset_refuses_unchained_rows():
    b = toy_batch()
    b["next_observations"][0] = [50, 50]  # not row 1's observation
    with pytest.raises(convert.ExportError, match="row 0: expected next_observations"):
        convert.d3rlpy_dataset(b, expert_only=True)


def test_export_of_a_control_task(tmp_path):
    """The exported MountainCar batch: D_E acts as the scripted expert, the conversions
    accept it, the evaluation seeds are lstdmu.evaluate's."""
    from benchmarks.peers.export import export
    from benchmarks.quality.control import mountaincar_expert

    from lstdmu.interaction.evaluation import episode_seeds

    (path,) = export(["mountaincar"], 1, tmp_path, {"mountaincar": (1,)})
    b = convert.load_batch(path)
    e = b["is_expert"]
    np.testing.assert_array_equal(b["actions"][e], mountaincar_expert(b["observations"][e]))
    assert b["terminals"][e][-1] or b["truncations"][e][-1]
    assert int(b["episode_starts"][e].sum()) == 1 and int(b["episode_starts"].sum()) == 301
    assert np.array_equal(b["eval_seeds"], episode_seeds(b["eval_seed"], 10))
    kw = convert.d3rlpy_dataset(b, expert_only=False)
    assert int(kw["terminals"].sum() + kw["timeouts"].sum()) == 301
    assert_same_transitions(kw, b, np.ones(len(e), dtype=bool))
    assert len(convert.imitation_transitions(b)["obs"]) == int(e.sum())


@pytest.mark.parametrize(
    "argv",
    [["export", "--tasks", "pong"], ["lstdmu", "--tasks", "cartpole,pong"],
     ["run", "--tasks", "pong"], ["train"], ["export", "--episodes", "cartpole=0"],
     ["run", "--data", "/nonexistent"], ["lstdmu", "--only-seeds", "5-x"]],
)  # fmt: skip
def test_cli_refuses_with_one_error_line(argv, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: "), err
    assert "Traceback" not in err


def test_cli_run_needs_the_peers_venv(tmp_path, capsys):
    convert.save_batch(tmp_path / convert.file_name("cartpole", 0, 2), toy_batch())
    code = main(["run", "--data", str(tmp_path), "--venv", str(tmp_path / "none"),
                 "--out", str(tmp_path / "p.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: --venv: expected the peers' venv")
    assert not (tmp_path / "p.csv").exists()


def peer_rows() -> list[dict]:
    rows = []
    for seed in (0, 1):
        for method, v in (("bc", 500.0), (DEFAULT_METHOD, 300.0 + 20 * seed),
                          ("peer:imitation-bc", 480.0 + 10 * seed)):  # fmt: skip
            rows.append(dict(task="cartpole", setting="expert_episodes=1", method=method,
                             seed=seed, metric="return", value=v, note=""))  # fmt: skip
    rows.append(dict(task="cartpole", setting="expert_episodes=1", method="bc", seed=7,
                     metric="return", value=0.0, note=""))  # a seed the peers lack  # fmt: skip
    return rows


def test_peers_section_on_the_peers_seeds():
    lines = report.peers_section(peer_rows(), {"cartpole": TASKS["cartpole"]})
    row = next(line for line in lines if line.startswith("| expert_episodes=1"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "310 [300, 320]" and cells[2] == "500 [500, 500]"  # seed 7 left out
    assert cells[3] == "485 [480, 490]"
    assert "2 seeds" in "\n".join(lines)
    # a peer is not counted as an lstdmu method against BC
    assert "peer:" not in report.when_to_use(report.Table(peer_rows()),
                                             {"cartpole": TASKS["cartpole"]})[0]  # fmt: skip


def test_read_peers_refuses_other_rows(tmp_path):
    report.write_csv(peer_rows(), tmp_path / "x.csv")
    why = report.read_peers(tmp_path / "x.csv")
    assert isinstance(why, str) and "expected methods named peer:" in why
    peers = [r for r in peer_rows() if r["method"].startswith("peer:")]
    report.write_csv(peers, tmp_path / "p.csv")
    assert len(report.read_peers(tmp_path / "p.csv")) == 2


def test_quality_report_only_merges_peers(tmp_path, capsys):
    from benchmarks.quality.__main__ import main as quality

    ours = [r for r in peer_rows() if not r["method"].startswith("peer:")]
    report.write_csv(ours, tmp_path / "results.csv")
    (tmp_path / "run.json").write_text(json.dumps(
        {"command": "earlier", "seeds": 2, "seconds": 1.0, "timing": {}, "tasks": ["cartpole"]}
    ))  # fmt: skip
    peers = [r for r in peer_rows() if r["method"].startswith("peer:")]
    report.write_csv(peers, tmp_path / "peers.csv")
    assert quality(["--report-only", "--out", str(tmp_path), "--peers",
                    str(tmp_path / "missing.csv")]) == 2  # fmt: skip
    assert capsys.readouterr().err.startswith("error: --peers: expected a CSV")
    assert quality(["--report-only", "--out", str(tmp_path), "--peers",
                    str(tmp_path / "peers.csv")]) == 0  # fmt: skip
    text = (tmp_path / "report.md").read_text()
    assert "## Peers" in text and "| peer:imitation-bc |" in text
    assert len(report.read_csv(tmp_path / "results.csv")) == len(ours)  # not merged into it


def test_files_filter_and_order(tmp_path):
    from benchmarks.peers.__main__ import _files

    for task, seed, n in [("acrobot", 0, 1), ("acrobot", 0, 5), ("cartpole", 1, 10),
                          ("cartpole", 0, 1), ("pong", 0, 1)]:  # fmt: skip
        (tmp_path / convert.file_name(task, seed, n)).write_bytes(b"")
    names = [f.name for f in _files(tmp_path, ["acrobot", "cartpole"], {"acrobot": (5,)})]
    assert names == ["cartpole-seed1-expert10.npz", "acrobot-seed0-expert5.npz",
                     "cartpole-seed0-expert1.npz"]  # fmt: skip


def test_peer_run_lockstep_evaluation_is_the_one_at_a_time_loop():
    """peer_run.evaluate steps the evaluation episodes together: the same returns and
    successes as each episode run alone (a greedy CartPole policy, three reset seeds)."""
    import importlib.util

    import gymnasium as gym
    from benchmarks.peers import build

    path = build.ROOT / "benchmarks" / "peers" / "peer_run.py"
    spec = importlib.util.spec_from_file_location("peer_run", path)
    peer_run = importlib.util.module_from_spec(spec)
    had_alias = hasattr(np, "float_")
    try:
        spec.loader.exec_module(peer_run)
    finally:
        if not had_alias and hasattr(np, "float_"):
            delattr(np, "float_")  # peer_run's alias for the peers' gymnasium: not for this process

    def act(obs):
        assert obs.ndim == 2  # a batch of the running episodes
        return (obs[:, 2] > 0).astype(np.int64)  # the angle alone: falls after a while

    seeds = np.array([3, 17, 40])
    env = gym.make("CartPole-v1")
    starts = np.stack([env.reset(seed=int(s))[0] for s in seeds])
    batch = {"env_id": "CartPole-v1", "eval_seeds": seeds, "eval_start_observations": starts,
             "success": "truncated"}  # fmt: skip
    returns, ok = [], []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        total, term, trunc = 0.0, False, False
        while not (term or trunc):
            obs, r, term, trunc, _ = env.step(int(act(obs[None])[0]))
            total += r
        returns.append(total)
        ok.append(not term)
    assert len(set(returns)) > 1  # episodes of different lengths: the lockstep matters
    got = peer_run.evaluate(act, batch)
    assert got == {"return": float(np.mean(returns)), "success": float(np.mean(ok))}
    with pytest.raises(RuntimeError, match="reset seed 3: expected the start"):
        peer_run.evaluate(act, {**batch, "eval_start_observations": starts + 1.0})


def test_table_on_some_seeds(tmp_path, capsys):
    report.write_csv(peer_rows(), tmp_path / "rows.csv")
    assert main(["table", "--only-seeds", "1", str(tmp_path / "rows.csv")]) == 0
    out = capsys.readouterr().out
    assert "(return, 1 seeds)" in out and "| 490 [490, 490] |" in out  # seed 1's 480 + 10
    assert main(["table", "--only-seeds", "1-x", str(tmp_path / "rows.csv")]) == 2
    assert capsys.readouterr().err.startswith("error: --only-seeds: expected seeds")
