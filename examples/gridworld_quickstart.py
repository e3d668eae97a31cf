"""Quick start: expert transitions in, feature expectation and LSPI policy out (GridWorld)."""

import gymnasium as gym
import numpy as np

import lstdmu
from lstdmu import exact
from lstdmu.features import StateAction, Tabular
from lstdmu.policies import TabularPolicy

env = gym.make("lstdmu/GridWorld-v0")
grid = env.unwrapped
P, terminal, R = grid.transition_matrix(), grid.terminal_states(), grid.state_rewards()
_, _, best = exact.value_iteration(P, R, 0.9, terminal)
expert = TabularPolicy(best, n_actions=4)

data = lstdmu.collect(env, expert, n_episodes=100, seed=0)  # expert transitions
phi = Tabular(25)
mu_hat = lstdmu.lstd_mu(data, phi, phi, gamma=0.9, ridge=0.1)  # LSTD-mu
mu_true = exact.feature_expectations(P, best, np.eye(25), 0.9, terminal)[0]
lspi = lstdmu.lspi(data, lambda s: R[s], StateAction(phi, 4), gamma=0.9, eps=0.1, max_iter=20)

np.set_printoptions(precision=3, suppress=True, linewidth=100)
print(f"{data}")
print("true mu_E(s0) on the 5x5 grid (top row y=4):\n", mu_true.reshape(5, 5)[::-1])
print("LSTD-mu estimate:\n", mu_hat.at_start().reshape(5, 5)[::-1])
print(f"||mu_hat - mu_E||_2 = {np.linalg.norm(mu_hat.at_start() - mu_true):.4f}")
print(
    f"LSPI: {lspi.n_iterations} iterations, converged={lspi.converged}; policy (0=N 1=S 2=E 3=W):"
)
print(lspi.policy(np.arange(25)).reshape(5, 5)[::-1])
