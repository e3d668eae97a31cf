"""The documentation's commands and code, run as a user runs them.

A *page* is ``README.md`` or a ``docs/*.md``. Its steps, in page order, are every line of
its ```` ```bash ```` blocks (one command each, a trailing ``  # comment`` dropped) and
every ```` ```python ```` block (given on stdin to the environment's ``python``). Blocks
that open with ``# sketch`` use names from elsewhere and are not run.

**A new shell.** When the repository has the ``.venv`` that ``make install`` creates,
every step runs in a new ``bash`` with a clean environment (``HOME`` a fresh folder and
``PATH=/usr/bin:/bin``, nothing else), after the README's set-up line exactly as the
README writes it (``source .venv/bin/activate``), from the repository's folder, then in
the page's folder: what a user has in a new terminal after the set-up. Without that
``.venv`` (a git worktree that borrows another environment), the steps run with the
running interpreter's ``bin`` first on the ``PATH`` and the environment inherited.

**Folders.** Each page runs in its own temporary folder, holding the files the
documentation says the user brings: ``examples/`` (the repository's), ``expert.npz`` and
``random.npz`` (GridWorld transitions: "your own expert data") and ``expert_policy.json``
(a policy saved with :func:`lstdmu.policies.serialize.save_policy`). A page that says it continues
another (``CONTINUES``) runs in that page's folder, after its steps. Steps run at most
once per session, in order, when a test asks for one (so a test of a later step first
runs the earlier ones: the commands depend on each other as they do for a user).

**Skipped** steps (``SKIP``, each with its reason) are not run, and neither do later
steps wait for them; ``SLOW`` steps run but their tests are marked slow; ``SHORTER``
rewrites a step to do the same with fewer repetitions.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
VENV = ROOT / ".venv"
TIMEOUT = 900

# pages that continue in another page's folder, after its steps (the page says so)
CONTINUES = {"docs/reward.md": "docs/tutorial.md"}

SKIP = [  # (pattern on the command, reason)
    (r"^make\b", "make targets take minutes (and make test runs these tests)"),
    (r"^source \.venv/bin/activate$", "the set-up itself: every step runs after it"),
    (r"--runs 100\b", "the full reproduction takes minutes"),
    (r"--scheduler tcp://host", "needs a Dask cluster on the network"),
]
SLOW: list[str] = []  # patterns of steps whose tests are marked slow
# (pattern, replacement): a reproduction with 2 runs per point instead of 20 makes the same
# figures, tasks and files (20 only repeats the runs with other seeds): seconds, not minutes
SHORTER = [(r"--runs 20\b", "--runs 2")]


def pages() -> list[str]:
    """Every page, as a path relative to the repository: the README, then ``docs/``."""
    return ["README.md"] + sorted(str(p.relative_to(ROOT)) for p in DOCS.glob("*.md"))


@dataclass(frozen=True)
class Step:
    page: str
    index: int
    kind: str  # "bash" or "python"
    text: str

    @property
    def id(self) -> str:
        first = self.text.strip().splitlines()[0] if self.kind == "python" else self.text
        return f"{self.page}:{self.index}:{first[:50]}"

    @property
    def command(self) -> str:
        """What runs: the text, with ``SHORTER``'s replacements."""
        out = self.text
        for pattern, replacement in SHORTER:
            out = re.sub(pattern, replacement, out)
        return out

    def skip_reason(self) -> str | None:
        if self.kind == "bash":
            for pattern, reason in SKIP:
                if re.search(pattern, self.text):
                    return reason
        return None

    @property
    def slow(self) -> bool:
        return self.kind == "bash" and any(re.search(p, self.text) for p in SLOW)


def param(step: Step):
    """``step`` as a pytest parameter: skipped with its reason, or marked slow."""
    import pytest

    marks = []
    if step.skip_reason():
        marks.append(pytest.mark.skip(reason=step.skip_reason()))
    elif step.slow:
        marks.append(pytest.mark.slow)
    return pytest.param(step, marks=marks, id=step.id)


def steps_of(page: str) -> list[Step]:
    text = (ROOT / page).read_text()
    out: list[Step] = []
    for kind, body in re.findall(r"^```(bash|python)\n(.*?)^```", text, flags=re.S | re.M):
        if kind == "python":
            if not body.startswith("# sketch"):
                out.append(Step(page, len(out), "python", body))
            continue
        for line in body.splitlines():
            cmd = line.split("  #")[0].strip()
            if cmd and not cmd.startswith("#"):
                out.append(Step(page, len(out), "bash", cmd))
    return out


def setup_lines() -> list[str]:
    """The commands of the README's set-up block (the first bash block under ``## Set-up``)."""
    section = README.read_text().split("\n## Set-up", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, flags=re.S).group(1)
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


def setup_line() -> str:
    """What a new shell runs before any command: the set-up block without ``make``."""
    lines = [c for c in setup_lines() if not c.startswith("make ")]
    assert len(lines) == 1, f"expected one set-up line besides make, got {lines}"
    return lines[0]


def new_shell() -> bool:
    return (VENV / "bin" / "activate").exists()


def user_files(folder: Path, with_data: bool = True) -> None:
    """The files the documentation says the user brings."""
    import gymnasium as gym
    import numpy as np

    import lstdmu
    from lstdmu import io as lio
    from lstdmu.policies import TabularPolicy, UniformPolicy
    from lstdmu.policies.serialize import save_policy
    from lstdmu.td import exact

    (folder / "examples").symlink_to(ROOT / "examples")
    if not with_data:
        return
    u = gym.make("lstdmu/GridWorld-v0").unwrapped
    _, _, best = exact.value_iteration(
        u.transition_matrix(), u.state_rewards(), 0.9, u.terminal_states()
    )
    expert = TabularPolicy(best, 4)
    rng = np.random.default_rng(0)
    lio.save(
        lstdmu.interaction.rollouts.simulate(u, expert, n_episodes=50, horizon=20, seed=rng),
        folder / "expert.npz",
    )
    lio.save(
        lstdmu.interaction.rollouts.simulate(
            u, UniformPolicy(4), n_episodes=200, horizon=20, seed=rng
        ),
        folder / "random.npz",
    )
    save_policy(expert, folder / "expert_policy")


def run_in_shell(script: str, folder: Path, home: Path, stdin: str | None = None):
    """``script`` in ``folder``: a new shell after the set-up, or (no ``.venv``) the old way."""
    if new_shell():
        line = (
            f"cd {shlex.quote(str(ROOT))} && {setup_line()} && "
            f"cd {shlex.quote(str(folder))} && {script}"
        )
        env = {"HOME": str(home), "PATH": "/usr/bin:/bin"}
        argv = ["bash", "-c", line]
    else:
        bin_dir = Path(sys.executable).parent
        env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
        env["MPLBACKEND"] = "Agg"
        argv = ["bash", "-c", script]
    return subprocess.run(
        argv, cwd=folder, env=env, input=stdin, capture_output=True, text=True, timeout=TIMEOUT
    )


@dataclass
class Page:
    name: str
    folder: Path
    home: Path
    steps: list[Step]
    before: Page | None = None
    results: dict[int, subprocess.CompletedProcess] = field(default_factory=dict)

    def run_all(self) -> None:
        if self.steps:
            self.result(len(self.steps) - 1)

    def result(self, index: int) -> subprocess.CompletedProcess | None:
        """The result of step ``index``, running every earlier step not yet run first."""
        if self.before is not None:
            self.before.run_all()
        for step in self.steps[: index + 1]:
            if step.index in self.results or step.skip_reason():
                continue
            if step.kind == "python":
                res = run_in_shell("python -", self.folder, self.home, stdin=step.text)
            else:
                res = run_in_shell(step.command, self.folder, self.home)
            self.results[step.index] = res
        return self.results.get(index)


class Pages:
    """Every page's runner, created on first use (one per session)."""

    def __init__(self, tmp_path_factory) -> None:
        self._factory = tmp_path_factory
        self._pages: dict[str, Page] = {}
        self._home: Path | None = None

    @property
    def home(self) -> Path:
        if self._home is None:  # one HOME for the session (matplotlib's caches built once)
            self._home = self._factory.mktemp("home")
        return self._home

    def __getitem__(self, name: str) -> Page:
        if name not in self._pages:
            before = self[CONTINUES[name]] if name in CONTINUES else None
            if before is not None:
                folder = before.folder
            else:
                folder = self._factory.mktemp(re.sub(r"\W", "_", name))
                user_files(folder, with_data=name != "docs/tutorial.md")
            self._pages[name] = Page(name, folder, self.home, steps_of(name), before)
        return self._pages[name]


def check(res: subprocess.CompletedProcess | None, step: Step) -> None:
    assert res is not None, f"{step.id}: not run"
    out = f"{step.text}\n--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}"
    assert res.returncode == 0, out
    assert "Traceback" not in res.stderr, out
