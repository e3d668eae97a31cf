"""Figures and the report of the reproduction, from the tidy table alone (no algorithm here).

The experiment-specific parts (what each figure shows, the claims and their thresholds)
live with each experiment (:mod:`.gridworld`, :mod:`.pendulum`); this module holds what
they share: the :class:`Summary` of the table, the plotting and verdict helpers, and the
assembly of ``report.md``. Every file is written atomically, and the bytes of a figure or
of the report depend only on the table and the configs (no date, no wall time), so
serial and parallel runs give identical files.
"""

from __future__ import annotations

import io
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_open
from .base import Claim, experiment_of, registered

__all__ = [
    "Summary",
    "bootstrap_ci",
    "claims",
    "metric_table",
    "plot_all",
    "save_figure",
    "summarise",
    "verdict",
    "write_report",
]

LABELS = {
    "lstd": "LSTD variant",
    "mc": "MC variant",
    "lstd_expert_only": "LSTD variant, D_E only",
}
COLORS = {"lstd": "tab:blue", "mc": "tab:orange", "lstd_expert_only": "tab:green"}

#: Metadata that keeps figure files identical from run to run (no date, no version).
PNG_METADATA = {"Software": None}
PDF_METADATA = {"CreationDate": None, "Producer": None, "Creator": None}


class Summary:
    """Values of a metric per (figure, variant, x), over runs."""

    def __init__(self, rows: Iterable[dict[str, Any]]) -> None:
        self.values: dict[tuple, list[float]] = defaultdict(list)
        for r in rows:
            self.values[(r["figure"], r["variant"], r["metric"], float(r["x"]))].append(
                float(r["value"])
            )

    def xs(self, figure: str, variant: str, metric: str) -> list[float]:
        return sorted(x for f, v, m, x in self.values if (f, v, m) == (figure, variant, metric))

    def get(self, figure: str, variant: str, metric: str, x: float) -> np.ndarray:
        return np.asarray(self.values.get((figure, variant, metric, float(x)), []), dtype=float)

    def mean(self, figure: str, variant: str, metric: str, x: float) -> float:
        """Mean over runs (NaN when there is no value)."""
        a = self.get(figure, variant, metric, x)
        return float(a.mean()) if a.size else float("nan")

    def has(self, figure: str) -> bool:
        return any(k[0] == figure for k in self.values)

    def variants(self, figure: str) -> list[str]:
        """The figure's variants: the known ones in ``LABELS`` order, then the others."""
        found = {v for f, v, _, _ in self.values if f == figure}
        return [v for v in LABELS if v in found] + sorted(found - set(LABELS))

    def curve(self, figure: str, variant: str, metric: str, ci: bool = True):
        """(x, mean, std, ci_low, ci_high) arrays over the xs of a curve."""
        xs = self.xs(figure, variant, metric)
        out = np.full((5, len(xs)), np.nan)
        for i, x in enumerate(xs):
            v = self.get(figure, variant, metric, x)
            v = v[np.isfinite(v)]
            if not v.size:
                continue
            out[:, i] = [x, v.mean(), v.std(ddof=1) if v.size > 1 else 0.0, v.mean(), v.mean()]
            if ci and v.size > 2 and np.ptp(v) > 0:
                out[3:, i] = bootstrap_ci(v)
        out[0] = xs
        return out


def bootstrap_ci(v: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """95% percentile-bootstrap confidence interval of the mean (``scipy.stats.bootstrap``)."""
    from scipy.stats import bootstrap

    res = bootstrap(
        (v,),
        np.mean,
        confidence_level=level,
        n_resamples=2000,
        rng=np.random.default_rng(0),
        method="percentile",
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def summarise(rows: Iterable[dict[str, Any]]) -> Summary:
    return Summary(rows)


def label(variant: str) -> str:
    return LABELS.get(variant, variant)


# -------------------------------------------------------------------- figures
def band(ax, c, color, label, marker="o"):
    """The mean and its 95% bootstrap CI (error bars and band), from a :meth:`Summary.curve`.

    Not +-1 std: for a norm or a capped count a std bar can leave the range the
    quantity lives in, the CI of the mean cannot.
    """
    x, m, _, lo, hi = c
    yerr = np.vstack([np.maximum(m - lo, 0.0), np.maximum(hi - m, 0.0)])
    ax.errorbar(x, m, yerr=yerr, color=color, marker=marker, ms=4, capsize=3, label=label)
    ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)


def legend_outside(ax, **kwargs) -> None:
    """A legend right of the axes, so that it covers no curve."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def save_figure(fig, out: Path, name: str) -> list[Path]:
    """Save ``name.png`` and ``name.pdf`` atomically, with fixed metadata; close ``fig``."""
    import matplotlib.pyplot as plt

    paths = []
    try:
        for ext, meta in (("png", PNG_METADATA), ("pdf", PDF_METADATA)):
            buf = io.BytesIO()  # rendered whole before the file is touched
            fig.savefig(buf, format=ext, dpi=130, bbox_inches="tight", metadata=meta)
            p = Path(out) / f"{name}.{ext}"
            with atomic_open(p, "wb") as fh:
                fh.write(buf.getvalue())
            paths.append(p)
    finally:
        plt.close(fig)
    return paths


def plot_all(
    rows: list[dict[str, Any]],
    out: Path,
    figures: Iterable[str],
    configs: Mapping[str, Any] | None = None,
) -> dict[str, list[Path]]:
    """Every requested figure that has rows, drawn by its experiment."""
    import matplotlib

    matplotlib.use("Agg")
    s = summarise(rows)
    done = {}
    for f in figures:
        if not s.has(f):
            continue
        exp = experiment_of(f)
        done[f] = exp.plot(f, s, Path(out), _config(exp, configs))
    return done


def _config(exp: Any, configs: Mapping[str, Any] | None) -> Any:
    cfg = (configs or {}).get(exp.name)
    if cfg is None:
        return exp.config_type()
    if isinstance(cfg, Mapping):
        return exp.config_type.from_dict(dict(cfg))
    return cfg


# --------------------------------------------------------------------- claims
def verdict(parts: Mapping[str, bool]) -> str:
    """All parts hold: confirmed; some: partly confirmed; none: refuted."""
    held = sum(parts.values())
    return "confirmed" if held == len(parts) else "partly confirmed" if held else "refuted"


def parts_text(parts: Mapping[str, bool]) -> str:
    return "; ".join(f"{k}: {'yes' if v else 'no'}" for k, v in parts.items())


def _claim_order(c: Claim) -> list[Any]:
    from .base import _natural

    return _natural(c.id)


def claims(
    rows: list[dict[str, Any]], configs: Mapping[str, Any] | None = None
) -> list[dict[str, str]]:
    """Verdicts on the registered claims (C1-C5) from the measured numbers.

    Only claims whose rows are present are judged. ``configs`` maps an experiment's
    name to its config (or its ``to_dict()``); absent ones use the defaults.
    """
    s = summarise(rows)
    found = []
    for exp in registered().values():
        cfg = _config(exp, configs)
        for fn in exp.claims:
            c = fn(s, cfg)
            if c is not None:
                found.append(c)
    return [c.as_dict() for c in sorted(found, key=_claim_order)]


def metric_table(s: Summary, figure: str, metric: str) -> list[str]:
    """A markdown table of ``metric``: mean ± std [95% CI] per x (rows) and variant."""
    vs = s.variants(figure)
    if not vs:
        return []
    lines = [
        f"### {figure}: {metric} (mean ± std [95% CI])",
        "",
        "| x | " + " | ".join(label(v) for v in vs) + " |",
        "| --- |" + " --- |" * len(vs),
    ]
    for x in s.xs(figure, vs[0], metric):
        cells = []
        for v in vs:
            a = s.get(figure, v, metric, x)
            if not a.size:
                cells.append("")
                continue
            lo_ci, hi_ci = bootstrap_ci(a) if a.size > 2 and np.ptp(a) > 0 else (a.mean(), a.mean())
            sd = a.std(ddof=1) if a.size > 1 else 0.0
            cells.append(f"{a.mean():.3f} ± {sd:.3f} [{lo_ci:.3f}, {hi_ci:.3f}]")
        lines.append(f"| {x:g} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def write_report(rows: list[dict[str, Any]], out: Path, figures: list[str], meta: dict) -> Path:
    """``report.md``: a verdict table, the measured numbers and the figures (atomically).

    ``meta`` is the content of ``config.json`` (runs, seed, version and each experiment's
    config under its name). The report holds no wall time or date: the same table gives
    the same bytes.
    """
    out = Path(out)
    exps = registered()
    configs = {name: meta.get(name) for name in exps}
    verdicts = claims(rows, configs)
    lines = [
        "# lstdmu reproduction of Klein, Geist & Pietquin (2011)",
        "",
        f"Runs per point: {meta.get('runs')}; base seed {meta.get('seed')}; "
        f"lstdmu {meta.get('version')}.",
        "Every setting (and the wall time) is in `config.json`; every run's rows are in "
        "`results.csv` (long form).",
        "",
        "## Verdicts",
        "",
        "| claim | verdict | measured | figure |",
        "| --- | --- | --- | --- |",
    ]
    for c in verdicts:
        lines.append(
            f"| {c['id']}: {c['claim']} | **{c['verdict']}** | {c['numbers']} | {c['figure']} |"
        )
    if not verdicts:
        lines.append("| (no claim can be judged from the figures run) | | | |")
    lines += ["", "## Figures", ""]
    for f in figures:
        if (out / f"{f}.png").exists():
            note = experiment_of(f).notes.get(f, "")
            lines += [f"### {f}", "", note, "", f"![{f}]({f}.png)", ""]
    s = summarise(rows)
    for exp in exps.values():
        wanted: Sequence[str] = [f for f in figures if f in exp.figures]
        if wanted:
            lines += exp.tables(s, wanted, _config(exp, configs))
    path = out / "report.md"
    with atomic_open(path) as fh:
        fh.write("\n".join(lines) + "\n")
    return path
