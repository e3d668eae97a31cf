"""The README's examples run as shown: its Python blocks, and its shell commands.

Shell commands run one by one with ``bash`` in one temporary folder, in README order,
with the venv's ``lstdmu`` first on the ``PATH``. Skipped, with the reason: ``make``
targets (minutes, and ``make test`` would run this test again), the full reproduction
(``--runs 100``), and a Dask cluster on another host (network). The 20-run reproduction
runs with 2 runs per point (the same figures, tasks and files; 20 only repeats the runs
with other seeds: seconds instead of minutes). The folder first holds the files the README says
the user brings: ``expert.npz`` and ``random.npz`` ("your own expert data", GridWorld)
and ``expert_policy.json`` (a policy saved with ``lstdmu.serialize.save_policy``).
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
TEXT = README.read_text()
# blocks that open with "# sketch" use names from elsewhere and are not run
BLOCKS = [
    b for b in re.findall(r"```python\n(.*?)```", TEXT, flags=re.S) if not b.startswith("# sketch")
]

SKIP = [  # (pattern, reason)
    (r"^make\b", "make targets take minutes (and make test runs these tests)"),
    (r"--runs 100\b", "the full reproduction takes minutes"),
    (r"--scheduler tcp://host", "needs a Dask cluster on the network"),
]
SHORTER = [(r"--runs 20\b", "--runs 2")]  # (pattern, replacement): fewer repetitions


def _commands() -> list[str]:
    out = []
    for block in re.findall(r"```bash\n(.*?)```", TEXT, flags=re.S):
        for line in block.splitlines():
            cmd = line.split("  #")[0].strip()
            if cmd and not cmd.startswith("#"):
                out.append(cmd)
    return out


COMMANDS = _commands()


def _param(cmd: str):
    for pattern, reason in SKIP:
        if re.search(pattern, cmd):
            return pytest.param(cmd, marks=pytest.mark.skip(reason=reason), id=cmd[:60])
    run = cmd
    for pattern, replacement in SHORTER:
        run = re.sub(pattern, replacement, run)
    return pytest.param(run, id=cmd[:60])


def test_readme_has_examples():
    assert BLOCKS and COMMANDS


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_block_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory):
    """A folder with the files the README's commands start from."""
    import gymnasium as gym

    import lstdmu
    from lstdmu import exact
    from lstdmu import io as lio
    from lstdmu.policies import TabularPolicy, UniformPolicy
    from lstdmu.serialize import save_policy

    folder = tmp_path_factory.mktemp("readme")
    (folder / "examples").symlink_to(README.parent / "examples")
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    _, _, best = exact.value_iteration(
        u.transition_matrix(), u.state_rewards(), 0.9, u.terminal_states()
    )
    expert = TabularPolicy(best, 4)
    rng = np.random.default_rng(0)
    lio.save(
        lstdmu.rollouts.simulate(u, expert, n_episodes=50, horizon=20, seed=rng),
        folder / "expert.npz",
    )
    random_data = lstdmu.rollouts.simulate(
        u, UniformPolicy(4), n_episodes=200, horizon=20, seed=rng
    )
    lio.save(random_data, folder / "random.npz")
    save_policy(expert, folder / "expert_policy")
    return folder


@pytest.mark.parametrize("cmd", [_param(c) for c in COMMANDS])
def test_readme_shell_command_runs(cmd, user_folder):
    bin_dir = Path(sys.executable).parent
    if not (bin_dir / "lstdmu").exists():
        pytest.skip(f"no lstdmu console script beside {sys.executable} (not installed)")
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    env["MPLBACKEND"] = "Agg"
    res = subprocess.run(
        ["bash", "-c", cmd], cwd=user_folder, env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0, f"{cmd}\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}"
    assert "Traceback" not in res.stderr
