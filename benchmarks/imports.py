"""Import cost: ``import lstdmu`` and the command line's ``--help`` / ``--version``.

    python -m benchmarks.imports [--repeats 7] [--before /path/to/other/src]

Each command runs in a fresh interpreter (``sys.executable``), all of them in turn
(round robin) ``--repeats`` times, so that the machine's load hits them alike; printed
are the median wall times and their ratio to ``python -c "import numpy"`` (the floor of
anything that uses numpy). With ``--before`` (a ``src`` folder of another checkout) the
same commands run on it too, in the same rounds (an older tree without ``--version``
fails it after the same imports: its time is still that of loading the command line).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = {
    "python -c pass": ["-c", "pass"],
    "import numpy": ["-c", "import numpy"],
    "import lstdmu": ["-c", "import lstdmu"],
    "import lstdmu.cli": ["-c", "import lstdmu.cli"],
    "lstdmu --help": ["-m", "lstdmu.cli", "--help"],
    "lstdmu --version": ["-m", "lstdmu.cli", "--version"],
}


def _time(args: list[str], src: str, check: bool) -> float:
    env = {**os.environ, "PYTHONPATH": src, "COLUMNS": "100"}
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, *args],
        env=env,
        check=check,
        stdout=subprocess.DEVNULL,
        stderr=None if check else subprocess.DEVNULL,
        cwd="/",
    )
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--before", default=None, help="src folder of the checkout to compare")
    args = ap.parse_args(argv)
    trees = {"after": str(ROOT / "src")}
    if args.before:
        trees["before"] = args.before
    times: dict[tuple[str, str], list[float]] = {}
    print(f"load before: {os.getloadavg()}")
    for _ in range(args.repeats):
        for tree, src in trees.items():
            for name, cmd in COMMANDS.items():
                times.setdefault((tree, name), []).append(_time(cmd, src, check=tree == "after"))
    med = {k: float(np.median(v)) for k, v in times.items()}
    print("| command | " + " | ".join(f"{t} (s) | {t} / numpy" for t in trees) + " |")
    print("|---|" + "---:|---:|" * len(trees))
    for name in COMMANDS:
        cells = []
        for tree in trees:
            m = med[(tree, name)]
            cells.append(f"{m:.3f} | {m / med[(tree, 'import numpy')]:.2f}")
        print(f"| `{name}` | " + " | ".join(cells) + " |")
    if args.before:
        for name in COMMANDS:
            r = med[("after", name)] / med[("before", name)]
            print(f"after / before, `{name}`: {r:.3f}")
    print(f"load after: {os.getloadavg()}; {args.repeats} rounds")


if __name__ == "__main__":
    main()
