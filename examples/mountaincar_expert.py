"""Save the scripted MountainCar-v0 expert as a policy file: push in the direction of the
velocity (``docs/tutorial.md``, step 1).

The controller is written as a greedy policy over a first-order Fourier basis, so that it
is an ordinary lstdmu policy that ``lstdmu collect --policy`` and ``lstdmu evaluate``
read: its one non-constant velocity feature ``cos(pi x_v)`` (``x_v`` the velocity scaled
to [0, 1]) is negative exactly when the car moves right.

    python examples/mountaincar_expert.py --out expert      # writes expert.json + arrays
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from lstdmu.features import Fourier, StateAction
from lstdmu.policies import GreedyPolicy
from lstdmu.policies.serialize import save_policy


def expert() -> GreedyPolicy:
    space = gym.make("MountainCar-v0").observation_space
    basis = Fourier(space.low, space.high, 1)  # c in {0,1}^2: 1, cos(pi x_v), cos(pi x_p), ...
    w = np.zeros((3, basis.n_features))
    w[0, 1], w[2, 1] = 1.0, -1.0  # Q(s, left) = cos(pi x_v), Q(s, right) = -cos(pi x_v)
    return GreedyPolicy(w.ravel(), StateAction(basis, 3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="expert", help="path without extension")
    args = parser.parse_args()
    print(f"wrote {save_policy(expert(), args.out)}")


if __name__ == "__main__":
    main()
