"""A learnt reward handed to an online agent: Stable-Baselines3's DQN on CartPole-v1.

A reward is learnt from a batch (10 expert episodes of a scripted controller and 300
random ones; the true reward, +1 per step, is never shown to the learner), saved as
``reward.json``, and given to DQN through :class:`lstdmu.interaction.wrappers.LearntReward`. The
same DQN, with the same hyperparameters and seeds, is trained on the true reward. Both
are then measured on the true return (at most 500) over the same start states.

Needs the optional extra ``[rl]`` (``pip install lstdmu[rl]``: stable-baselines3, torch).

Run:  python examples/learnt_reward_dqn.py [--algorithm abbeel-ng] [--steps 20000] [--seeds 0 1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import lstdmu
from lstdmu.features import RBF, StateAction
from lstdmu.interaction.wrappers import LearntReward
from lstdmu.irl import ALGORITHMS, BatchProblem
from lstdmu.policies.serialize import save_reward

ENV_ID = "CartPole-v1"
GAMMA = 0.95  # the discount of the reward's learning and of both agents


def expert(obs: np.ndarray) -> np.ndarray:
    """Push towards where the pole is falling, with a little cart centring: 500 steps."""
    x, x_dot, theta, theta_dot = np.asarray(obs, dtype=np.float64).T
    return (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(np.int64)


def learn_reward(algorithm: str, out: Path, seed: int) -> Path:
    """The reward ``lstdmu learn`` would write, from 10 expert and 300 random episodes."""
    env = gym.make(ENV_ID)
    expert_data = lstdmu.collect(env, expert, n_episodes=10, seed=seed)
    data = lstdmu.concatenate(
        [expert_data, lstdmu.collect(env, "random", n_episodes=300, seed=seed + 1)]
    )
    phi = RBF.from_data(np.concatenate([data.observations, data.next_observations]), 4)
    problem = BatchProblem(
        expert=expert_data, data=data, phi=phi, psi_sa=StateAction(phi, 2), gamma=GAMMA,
        lspi_eps=0.01, lspi_max_iter=30,
    )
    options = {"max_iter": 10} if algorithm == "abbeel-ng" else {}
    learner = ALGORITHMS[algorithm].from_problem(problem, **options).fit(expert_data)
    return save_reward(learner.reward_, out / f"reward-{algorithm}")


def train_dqn(env: gym.Env, steps: int, seed: int):
    from stable_baselines3 import DQN

    # rl-baselines3-zoo's CartPole-v1 settings, but the discount
    model = DQN(
        "MlpPolicy", env, learning_rate=2.3e-3, batch_size=64, buffer_size=100_000,
        learning_starts=1000, gamma=GAMMA, target_update_interval=10, train_freq=256,
        gradient_steps=128, exploration_fraction=0.16, exploration_final_eps=0.04,
        policy_kwargs={"net_arch": [256, 256]}, seed=seed, verbose=0, device="cpu",
    )
    return model.learn(total_timesteps=steps)


def true_returns(model, n_episodes: int, seed: int) -> np.ndarray:
    """Undiscounted true return of the greedy agent, episode ``i`` from ``reset(seed + i)``."""
    env = gym.make(ENV_ID)
    out = []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, terminated, truncated, _ = env.step(int(action))
            total, done = total + r, terminated or truncated
        out.append(total)
    return np.asarray(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", default="abbeel-ng", choices=sorted(ALGORITHMS))
    parser.add_argument("--reward", type=Path, help="a reward.json to use instead of learning")
    parser.add_argument("--steps", type=int, default=20_000, help="DQN steps per agent")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", type=Path, default=Path("out/learnt_reward_dqn"))
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    start = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    reward = args.reward or learn_reward(args.algorithm, args.out, seed=0)
    print(f"reward: {reward} ({time.perf_counter() - start:.0f} s)")
    rows = {"true reward": [], "learnt reward": []}
    for seed in args.seeds:
        for name in rows:
            env = gym.make(ENV_ID)
            if name == "learnt reward":
                env = LearntReward(env, reward)
            t = time.perf_counter()
            model = train_dqn(env, args.steps, seed)
            r = true_returns(model, args.episodes, seed=10_000)
            rows[name].append(r.mean())
            print(f"  seed {seed}, DQN on the {name}: true return {r.mean():.1f} +- {r.std():.1f} "
                  f"({time.perf_counter() - t:.0f} s)")
    print(f"\nDQN, {args.steps} steps, true return over {args.episodes} episodes (at most 500):")
    for name, means in rows.items():
        m = np.asarray(means)
        print(f"  {name:<14} {m.mean():6.1f}  (per seed: {', '.join(f'{x:.0f}' for x in m)})")
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
