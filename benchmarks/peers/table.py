"""``table``: the peers beside lstdmu's BC and default method, from CSVs of rows."""

from __future__ import annotations

from pathlib import Path


def comparison(paths: list[Path], seeds: set[int] | None = None) -> str:
    """The markdown of :func:`benchmarks.quality.report.peers_section` over ``paths``' rows
    (the control tasks present; ``seeds``: only those seeds' rows), with each method's
    mean fit time."""
    from benchmarks.quality import TASKS
    from benchmarks.quality.report import Table, peers_section, read_csv

    rows = [r for p in paths for r in read_csv(p) if seeds is None or r["seed"] in seeds]
    tasks = {n: t for n, t in TASKS.items() if any(r["task"] == n for r in rows)}
    lines = peers_section(rows, tasks)
    tab = Table(rows)
    lines += ["Mean fit seconds per batch (one process, 1 thread):", "",
              "| task | " + " | ".join(sorted({r["method"] for r in rows})) + " |",
              "|---|" + "---:|" * len({r["method"] for r in rows})]  # fmt: skip
    for n in tasks:
        cells = []
        for m in sorted({r["method"] for r in rows}):
            v = [x for s in tab.order[n] for x in tab.get(n, s, m, "fit_seconds")]
            cells.append(f"{sum(v) / len(v):.1f}" if v else "-")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
