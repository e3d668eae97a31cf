"""``benchmarks.newcomer``: the advice read from ``lstdmu learn``'s warnings as a user
reads it, the Taxi expert (shortest paths on the known map), and the budget's Ctrl-C
reaching ``learn`` when the benchmark itself runs as a background job."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest
from benchmarks._common import ctrl_c_reaches_the_child
from benchmarks.newcomer import advice, taxi_expert, with_advice


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("no advice here", []),
        ("the goal may be invisible; try --gamma 0.986 (measured, docs/tutorial.md)",
         ["--gamma", "0.986"]),
        ("a coarser rbf:K; try --ridge 0.01, or try --gamma 0.99 --fresh",
         ["--ridge", "0.01", "--gamma", "0.99", "--fresh"]),
        ("try --gamma\n   0.99 first; later try --gamma 0.995", ["--gamma", "0.995"]),
    ],
)  # fmt: skip
def test_advice_is_read_as_given(text, expected):
    assert advice(text) == expected


def test_with_advice_replaces_a_given_option_and_adds_the_others():
    args = ["e.npz", "--gamma", "0.9", "--fresh", "--env", "X-v0"]
    got = with_advice(args, ["--gamma", "0.99", "--ridge", "0.01", "--fresh"])
    assert got == ["e.npz", "--env", "X-v0", "--gamma", "0.99", "--ridge", "0.01", "--fresh"]


def test_taxi_expert_delivers_from_every_start():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("Taxi-v4")
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        for _ in range(30):  # the map's longest delivery is well under 30 steps
            obs, reward, terminated, truncated, _ = env.step(taxi_expert(obs))
            assert reward != -10  # never an illegal pick-up or drop-off
            if terminated:
                break
        assert terminated, seed
    env.close()
    batch = np.arange(500)
    assert taxi_expert(batch).shape == (500,) and isinstance(taxi_expert(7), int)


def test_a_child_gets_ctrl_c_although_the_parent_ignores_it():
    code = (
        "import time\ntry:\n    print('ready', flush=True)\n    time.sleep(60)\n"
        "except KeyboardInterrupt:\n    raise SystemExit(7)"
    )
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                preexec_fn=ctrl_c_reaches_the_child)  # fmt: skip
    finally:
        signal.signal(signal.SIGINT, old)
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 7  # ignored, it would sleep on and time out
    finally:
        proc.kill()
        proc.stdout.close()


def test_the_cloning_advice_is_taken_beside_the_gamma_advice():
    # learn prints the horizon warning before the fit and the cloning one after it
    text = ("the goal may be invisible; try --gamma 0.986 (measured, docs/tutorial.md) "
            "behaviour cloning explains the expert's actions clearly better; try --auto "
            "(cross-validation on held-out expert episodes over abbeel-ng, scirl, csi and bc; "
            "measured, benchmarks/AUTO21.md: MountainCar-v0 -130 against -126)")  # fmt: skip
    assert advice(text) == ["--gamma", "0.986", "--auto"]
    got = with_advice(["e.npz", "--features", "rbf:3"], advice(text))
    assert got == ["e.npz", "--features", "rbf:3", "--gamma", "0.986", "--auto"]
