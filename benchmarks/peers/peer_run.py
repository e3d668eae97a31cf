"""Train and evaluate the peers on exported batches: run in the peers' venv only.

``python benchmarks/peers/peer_run.py --out FILE [--methods ...] [--jobs N] FILE.npz ...``
(normally through ``python -m benchmarks.peers run``). Imports numpy, gymnasium,
imitation, d3rlpy (and torch, which they need) and :mod:`convert` beside this file
(numpy only): nothing of the project.

Methods, each seeded from (seed, task, expert episodes, method):

- ``peer:imitation-bc``: ``imitation.algorithms.bc.BC`` on ``D_E`` (its defaults: a
  32x32 MLP policy, batch 32, Adam, entropy weight 1e-3) for ``--bc-steps`` batches;
- ``peer:d3rlpy-bc``: ``d3rlpy.algos.DiscreteBC`` on ``D_E`` (its defaults: 256x256,
  batch 100, lr 1e-3) for ``--bc-steps`` gradient steps;
- ``peer:d3rlpy-cql``: ``d3rlpy.algos.DiscreteCQL`` on ``D_E`` + the random batch with
  the environment's rewards (offline RL: it sees rewards, which no lstdmu method nor
  BC does), its defaults but the learning rate and the target network's update
  interval (see ``CQL_LEARNING_RATE``), for ``--cql-steps`` steps, on the batches of
  ``--cql-episodes`` expert episodes (default 10: the budget).

Each policy is run greedily on the exported evaluation seeds, one episode per seed
(the start observation checked against the exported one); rows ``return``
(undiscounted), ``success`` (terminated, or not terminated for CartPole's
``truncated``) and ``fit_seconds`` in the quality benchmark's long form.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
import zlib
from pathlib import Path

import numpy as np

warnings.simplefilter("ignore")  # the peers' deprecation notes, on every file
if not hasattr(np, "float_"):
    # imitation pins gymnasium 0.29.1, whose Acrobot integrates with np.float_ (float64's
    # alias, gone in numpy 2), and pip resolves numpy 2 beside it: the alias restored
    np.float_ = np.float64  # noqa: NPY201 - the alias itself, for the peers

sys.path.insert(0, str(Path(__file__).resolve().parent))
import convert  # noqa: E402

COLUMNS = ("task", "setting", "method", "seed", "metric", "value", "note")
METHODS = ("imitation-bc", "d3rlpy-bc", "d3rlpy-cql")
# the budget (docs/quality/peers/README.md): both BCs reach 500 on CartPole's 10 episodes
# in 1000 steps; a d3rlpy step costs 8 ms on an idle core, 45 ms on a shared, loaded one
BC_STEPS = 1000
CQL_STEPS = 3000
# d3rlpy's CQL defaults are Atari's (lr 6.25e-5, target network every 8000 steps): too
# slow for 3000 steps, so Adam's usual lr and a target update every 500 steps
CQL_LEARNING_RATE = 3e-4
CQL_TARGET_UPDATE = 500
CQL_EPISODES = (10,)  # CQL only on the batches with this many expert episodes


def method_seed(batch: dict, method: str) -> int:
    key = [batch["seed"], batch["expert_episodes"], zlib.crc32(batch["task"].encode()),
           METHODS.index(method)]  # fmt: skip
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def _seed_all(seed: int) -> None:
    import torch

    torch.manual_seed(seed)


def train_imitation_bc(batch: dict, env, seed: int, steps: int):
    import tempfile

    from imitation.algorithms import bc
    from imitation.data import types
    from imitation.util import logger

    _seed_all(seed)
    demos = types.Transitions(**convert.imitation_transitions(batch))
    trainer = bc.BC(
        observation_space=env.observation_space, action_space=env.action_space,
        demonstrations=demos, rng=np.random.default_rng(seed), device="cpu",
        custom_logger=logger.configure(tempfile.mkdtemp(prefix="peers-imitation-"), []),
    )  # fmt: skip
    trainer.train(n_batches=steps, progress_bar=False, log_interval=10**9)
    policy = trainer.policy

    def act(obs: np.ndarray) -> np.ndarray:
        return policy.predict(obs, deterministic=True)[0]

    return act


def _d3rlpy_dataset(batch: dict, env, expert_only: bool):
    import d3rlpy

    return d3rlpy.dataset.MDPDataset(
        **convert.d3rlpy_dataset(batch, expert_only=expert_only),
        action_space=d3rlpy.ActionSpace.DISCRETE, action_size=int(env.action_space.n),
    )  # fmt: skip


def _fit(algo, dataset, steps: int) -> None:
    import d3rlpy

    algo.fit(dataset, n_steps=steps, n_steps_per_epoch=steps, show_progress=False,
             logger_adapter=d3rlpy.logging.NoopAdapterFactory(), save_interval=10**9)  # fmt: skip


def train_d3rlpy_bc(batch: dict, env, seed: int, steps: int):
    import d3rlpy

    d3rlpy.seed(seed)
    _seed_all(seed)
    algo = d3rlpy.algos.DiscreteBCConfig().create(device="cpu:0")
    _fit(algo, _d3rlpy_dataset(batch, env, expert_only=True), steps)
    return lambda obs: algo.predict(np.asarray(obs, dtype=np.float32))


def train_d3rlpy_cql(batch: dict, env, seed: int, steps: int):
    import d3rlpy

    d3rlpy.seed(seed)
    _seed_all(seed)
    algo = d3rlpy.algos.DiscreteCQLConfig(
        learning_rate=CQL_LEARNING_RATE, target_update_interval=CQL_TARGET_UPDATE
    ).create(device="cpu:0")
    _fit(algo, _d3rlpy_dataset(batch, env, expert_only=False), steps)
    return lambda obs: algo.predict(np.asarray(obs, dtype=np.float32))


TRAIN = {"imitation-bc": train_imitation_bc, "d3rlpy-bc": train_d3rlpy_bc,
         "d3rlpy-cql": train_d3rlpy_cql}  # fmt: skip


def evaluate(act, batch: dict) -> dict[str, float]:
    """Mean return and success share over the exported evaluation seeds: one environment
    per seed, stepped in lockstep, the policy asked once per step for every running one
    (a greedy policy: the same episodes as one at a time, in fewer calls)."""
    import gymnasium as gym

    envs = [gym.make(batch["env_id"]) for _ in batch["eval_seeds"]]
    obs = []
    for env, seed, start in zip(envs, batch["eval_seeds"], batch["eval_start_observations"],
                                strict=True):  # fmt: skip
        o, _ = env.reset(seed=int(seed))
        if not np.allclose(o, start, rtol=0, atol=1e-6):
            raise RuntimeError(f"reset seed {seed}: expected the start {start}, got {o}")
        obs.append(np.asarray(o))
    n = len(envs)
    returns, terminated, running = np.zeros(n), np.zeros(n, dtype=bool), np.ones(n, dtype=bool)
    while running.any():
        idx = np.flatnonzero(running)
        acts = np.asarray(act(np.stack([obs[i] for i in idx]))).reshape(-1)
        for i, a in zip(idx, acts, strict=True):
            o, r, term, trunc, _ = envs[i].step(int(a))
            obs[i], returns[i] = np.asarray(o), returns[i] + float(r)
            terminated[i], running[i] = term, not (term or trunc)
    for env in envs:
        env.close()
    ok = terminated if batch["success"] == "terminated" else ~terminated
    return {"return": float(np.mean(returns)), "success": float(np.mean(ok))}


def run_file(
    path: str, methods: list[str], bc_steps: int, cql_steps: int, cql_episodes: tuple[int, ...]
) -> list[dict]:
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    batch = convert.load_batch(Path(path))
    env = gym.make(batch["env_id"])
    base = dict(task=batch["task"], setting=f"expert_episodes={batch['expert_episodes']}",
                seed=batch["seed"])  # fmt: skip
    rows = []
    for m in methods:
        if m == "d3rlpy-cql" and cql_episodes and batch["expert_episodes"] not in cql_episodes:
            continue
        steps = cql_steps if m == "d3rlpy-cql" else bc_steps
        note = f"{steps} gradient steps"
        t0 = time.perf_counter()
        try:
            act = TRAIN[m](batch, env, method_seed(batch, m), steps)
            sec = time.perf_counter() - t0
            metrics = evaluate(act, batch)
        except Exception as exc:  # noqa: BLE001 - a failed peer is a row with its message
            rows.append(dict(base, method=f"peer:{m}", metric="failed", value=float("nan"),
                             note=f"{type(exc).__name__}: {exc}"[:300]))  # fmt: skip
            continue
        for k, v in {**metrics, "fit_seconds": sec}.items():
            rows.append(dict(base, method=f"peer:{m}", metric=k, value=v, note=note))
    return rows


def main() -> int:
    p = argparse.ArgumentParser(prog="peer_run.py")
    p.add_argument("files", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--bc-steps", type=int, default=BC_STEPS)
    p.add_argument("--cql-steps", type=int, default=CQL_STEPS)
    p.add_argument(
        "--cql-episodes",
        default=",".join(map(str, CQL_EPISODES)),
        help="CQL only on the batches of these expert-episode counts ('all': every)",
    )
    p.add_argument("--jobs", type=int, default=1)
    a = p.parse_args()
    methods = a.methods.split(",")
    cql_eps = () if a.cql_episodes == "all" else tuple(int(x) for x in a.cql_episodes.split(","))
    args = [(f, methods, a.bc_steps, a.cql_steps, cql_eps) for f in a.files]
    rows: list[dict] = []
    t0 = time.perf_counter()
    if a.jobs > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(a.jobs) as pool:
            for i, out in enumerate(pool.imap(_star, args)):
                rows += out
                _progress(i, len(args), args[i][0], t0)
    else:
        for i, x in enumerate(args):
            rows += run_file(*x)
            _progress(i, len(args), x[0], t0)
    with open(a.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {a.out} ({len(rows)} rows)", file=sys.stderr)
    return 0


def _progress(i: int, n: int, path: str, t0: float) -> None:
    print(f"[{i + 1}/{n}] {Path(path).name} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr,
          flush=True)  # fmt: skip


def _star(x: tuple) -> list[dict]:
    return run_file(*x)


if __name__ == "__main__":
    raise SystemExit(main())
