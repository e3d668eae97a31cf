"""The SCIRL / CSI authors' mountain car for the command line (``docs/algorithms.md``).

Run as a script, it writes one run's data of the authors' protocol, as the library's
fig6 experiment draws it (``lstdmu reproduce mountaincar``, run ``--seed``, base seed 0):
``mcar_expert.npz``, the first ``--samples`` transitions of episodes of the expert that
pushes in the direction of the velocity, from position U[-1.2, -0.9] and velocity
U[-0.07, 0] (the last one marked truncated), and ``mcar_random.npz``, 1000 random-action
episodes of 5 steps from uniform start states, for LSPI::

    python examples/mountaincar_authors.py --seed 0

Imported (``lstdmu evaluate --import examples.mountaincar_authors``), it registers
``examples/MountainCarAuthors-v0``: mountain car started uniformly outside the goal
(position U[-1.2, 0.5], velocity U[-0.07, 0.07]) and cut at 300 steps, the authors'
evaluation, so that ``evaluate``'s mean length is their mean steps to the goal (fig6
draws 10 such start states per run; the authors 100, counting one step more).
"""

from __future__ import annotations

import argparse

import gymnasium

AUTHORS_ID = "examples/MountainCarAuthors-v0"
if AUTHORS_ID not in gymnasium.registry:
    gymnasium.register(
        id=AUTHORS_ID,
        entry_point="lstdmu.envs.mountaincar:MountainCarEnv",
        max_episode_steps=300,
        kwargs={"start_low": (-1.2, -0.07), "start_high": (0.5, 0.07)},
    )


def write(seed: int = 0, samples: int = 100, prefix: str = "mcar") -> tuple[str, str]:
    """``PREFIX_expert.npz`` and ``PREFIX_random.npz`` of fig6's run ``seed``."""
    from lstdmu import io
    from lstdmu.experiments.mountaincar import MountainCarExperiment, first_transitions, run_data

    cfg = MountainCarExperiment()
    if not 1 <= samples <= max(cfg.expert_samples):
        raise SystemExit(f"--samples: expected 1 to {max(cfg.expert_samples)}, got {samples}")
    episodes, batch, _ = run_data(cfg, 0, int(seed))
    expert = io.save(first_transitions(episodes, samples), f"{prefix}_expert.npz")
    other = io.save(batch, f"{prefix}_random.npz")
    return str(expert), str(other)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="fig6's run index")
    parser.add_argument("--samples", type=int, default=100, help="expert transitions")
    parser.add_argument("--prefix", default="mcar", help="file names PREFIX_expert.npz, ...")
    args = parser.parse_args()
    print("wrote", *write(args.seed, args.samples, args.prefix))


if __name__ == "__main__":
    main()
