"""``build``: the peers' own virtual environment, separate from the project's.

imitation and d3rlpy pin their own dependency versions (gymnasium, torch, ...), so
they are installed by pip, as it resolves them, into a venv of their own
(default ``.venv-peers/`` at the repository root, git-ignored); the project's env
never imports them.

PyTorch is installed first, on its own, as ``torch==2.13.0`` (``TORCH``): on this
project's machines pip finds that version as a CPU build on local disk, whereas a
plain ``torch`` requirement (what imitation and d3rlpy ask for) pulls a multi-GB CUDA
build from the index. The peers are then installed with the same pin, so pip keeps
that torch. ``pip freeze`` of that venv is written to a lock-like text file
(default ``benchmarks/peers/peers-lock.txt``) that the results quote. A stamp in the
venv records what was asked for: a rerun with the same request and a venv that
imports every package does nothing.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_VENV = ROOT / ".venv-peers"
DEFAULT_LOCK = Path(__file__).resolve().parent / "peers-lock.txt"
PACKAGES = ("imitation", "d3rlpy")
TORCH = "torch==2.13.0"  # the CPU build on local disk (see above)
# what the peers' script imports: the venv is complete when all of them import
IMPORTS = ("numpy", "gymnasium", "torch", "imitation", "d3rlpy")
STAMP = "peers-build.json"


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def requirements(torch: str) -> list[str]:
    """What pip is asked for: ``torch`` (or a pinned build of it) and the two peers."""
    return [torch, *PACKAGES]


def is_complete(venv: Path, torch: str) -> bool:
    """The venv was built for this request and imports every package."""
    stamp = venv / STAMP
    if not (venv_python(venv).is_file() and stamp.is_file()):
        return False
    try:
        if json.loads(stamp.read_text()).get("requirements") != requirements(torch):
            return False
    except json.JSONDecodeError:
        return False
    code = "import " + ", ".join(IMPORTS)
    return subprocess.run([venv_python(venv), "-c", code], capture_output=True).returncode == 0


def build(venv: Path, torch: str, lock: Path, python: str = sys.executable) -> int:
    """Create or complete ``venv``; write ``lock``. Returns an exit code."""
    if is_complete(venv, torch):
        print(f"{venv} is complete (imports {', '.join(IMPORTS)}): nothing to do")
        return 0
    py = venv_python(venv)
    if not py.is_file():
        subprocess.run([python, "-m", "venv", str(venv)], check=True)
    reqs = requirements(torch)
    pip = [str(py), "-m", "pip", "install", "--disable-pip-version-check"]
    done = subprocess.run([*pip, torch])  # first and alone: see the module's docstring
    if done.returncode == 0:
        done = subprocess.run([*pip, *reqs])
    if done.returncode != 0:
        print(f"error: pip install {' '.join(reqs)} failed in {venv} (exit {done.returncode})",
              file=sys.stderr)  # fmt: skip
        return 2
    freeze = subprocess.run([str(py), "-m", "pip", "freeze", "--all"], capture_output=True,
                            text=True, check=True).stdout  # fmt: skip
    version = subprocess.run([str(py), "-c", "import sys; print(sys.version.split()[0])"],
                             capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    lock.parent.mkdir(parents=True, exist_ok=True)
    lock.write_text(
        "# The peers' venv, as pip resolved it (python -m benchmarks.peers build).\n"
        f"# python {version}; asked for: {' '.join(reqs)}\n" + freeze
    )
    (venv / STAMP).write_text(json.dumps({"requirements": reqs, "python": version}) + "\n")
    print(f"built {venv}; versions in {lock}")
    return 0
