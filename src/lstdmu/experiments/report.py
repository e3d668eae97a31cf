"""Figures and the report of the reproduction, from the tidy table alone (no algorithm here)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Summary", "claims", "plot_all", "summarise", "write_report"]

LABELS = {
    "lstd": "LSTD variant",
    "mc": "MC variant",
    "lstd_expert_only": "LSTD variant, D_E only",
}
COLORS = {"lstd": "tab:blue", "mc": "tab:orange", "lstd_expert_only": "tab:green"}
SUCCESS = 3000.0  # balancing steps of a success (the evaluation cap)
PICKS = {
    "balancing_steps": "lowest true error",
    "balancing_steps_by_estimate": "lowest estimated error",
    "balancing_steps_first": "first policy",
}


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

    def variants(self, figure: str) -> list[str]:
        found = {v for f, v, _, _ in self.values if f == figure}
        return [v for v in LABELS if v in found]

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
    """95% bootstrap confidence interval of the mean (``scipy.stats.bootstrap``, BCa)."""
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


# -------------------------------------------------------------------- figures
def _band(ax, c, color, label, marker="o"):
    x, m, s, lo, hi = c
    ax.errorbar(x, m, yerr=s, color=color, marker=marker, ms=4, capsize=3, label=label)
    ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)


def _save(fig, out: Path, name: str) -> list[Path]:
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=130, bbox_inches="tight")
        paths.append(p)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return paths


def _expert_x(s: Summary, variant: str) -> dict[float, float]:
    """Mean number of expert transitions at each number of expert trajectories."""
    return {
        x: float(s.get("fig1", variant, "expert_transitions", x).mean())
        for x in s.xs("fig1", variant, "expert_transitions")
    }


def plot_fig1(s: Summary, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = [
        ("best_true_error", r"best $\|\mu^{\pi_j}(s_0)-\mu^{\pi_E}(s_0)\|_2$ (by true error)"),
        ("best_estimated_error", "true error of the policy picked by the estimate"),
        ("best_iteration", "iteration of the best policy"),
    ]
    for ax, (metric, title) in zip(axes, panels, strict=True):
        for v in s.variants("fig1"):
            c = s.curve("fig1", v, metric)
            tx = _expert_x(s, v)
            c[0] = [tx.get(x, x) for x in c[0]]
            _band(ax, c, COLORS[v], LABELS[v])
        ax.set_xscale("log")
        ax.set_xlabel("expert transitions (mean over runs)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(
        "Fig. 1 - GridWorld: error vs number of expert samples "
        "(mean, std bars, 95% bootstrap CI band)"
    )
    return _save(fig, out, "fig1")


def plot_fig23(s: Summary, out: Path, figure: str) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, 2 if figure == "fig3" else 1, figsize=(13 if figure == "fig3" else 7, 4.2), squeeze=False
    )
    ax = axes[0, 0]
    for v in s.variants(figure):
        c = s.curve(figure, v, "balancing_steps", ci=figure == "fig3")
        if figure == "fig2":
            ax.plot(c[0], c[1], marker="o", ms=4, color=COLORS[v], label=LABELS[v])
        else:
            _band(ax, c, COLORS[v], LABELS[v])
    ax.set_xlabel("sub-optimal transitions given to LSPI")
    ax.set_ylabel("balancing steps (policy with the lowest true error)")
    ax.set_ylim(-100, 3200)
    ax.grid(alpha=0.3)
    ax.legend()
    if figure == "fig3":
        ax2 = axes[0, 1]
        for v in s.variants(figure):
            for metric, style in (
                ("balancing_steps", "-"),
                ("balancing_steps_by_estimate", "--"),
                ("balancing_steps_first", ":"),
            ):
                xs = s.xs(figure, v, metric)
                share = [np.mean(s.get(figure, v, metric, x) >= SUCCESS) for x in xs]
                ax2.plot(
                    xs,
                    share,
                    style,
                    color=COLORS[v],
                    label=f"{LABELS[v]}: {PICKS[metric]}",
                )
        ax2.set_xlabel("sub-optimal transitions given to LSPI")
        ax2.set_ylabel("share of runs balancing 3000 steps")
        ax2.set_ylim(-0.05, 1.05)
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=7)
        fig.suptitle(
            "Fig. 3 - pendulum: balancing steps vs sub-optimal samples "
            "(mean, std bars, 95% bootstrap CI band; right: success share by policy choice)"
        )
    else:
        fig.suptitle("Fig. 2 - pendulum: balancing steps vs sub-optimal samples (one run per N)")
    return _save(fig, out, figure)


CRITERIA = [
    ("true_error", r"true $\|\mu^{\pi_j}-\mu^{\pi_E}\|$"),
    ("estimated_error", r"estimated $\|\hat\mu^{\pi_j}-\hat\mu_E\|$"),
    ("t", r"halting criterion $t^{(j)}$"),
    ("objective", r"$V^{\pi_E}(s_0)-V^{\pi_j}(s_0)$"),
]


def plot_fig4(s: Summary, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for metric, label in CRITERIA:
        c = s.curve("fig4", "mc", metric, ci=False)
        ax.plot(c[0], c[1], marker="o", ms=3, label=label)
    ax.set_xlabel("iteration j")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Fig. 4 - criteria vs iteration, one run of the MC variant (GridWorld)")
    return _save(fig, out, "fig4")


def plot_fig5(s: Summary, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    tx = _expert_x(s, "lstd")
    for i, (metric, label) in enumerate(CRITERIA):
        c = s.curve("fig5", "lstd", metric)
        c[0] = [tx.get(x, x) for x in c[0]]
        _band(ax, c, f"C{i}", label)
    ax.set_xscale("log")
    ax.set_xlabel("expert transitions (mean over runs)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(
        "Fig. 5 - criteria vs expert samples, LSTD variant (best policy; t at halt)", fontsize=10
    )
    return _save(fig, out, "fig5")


def plot_all(
    rows: list[dict[str, Any]], out: Path, figures: Iterable[str]
) -> dict[str, list[Path]]:
    import matplotlib

    matplotlib.use("Agg")
    s = summarise(rows)
    done = {}
    for f in figures:
        if not any(k[0] == f for k in s.values):
            continue
        if f == "fig1":
            done[f] = plot_fig1(s, out)
        elif f in ("fig2", "fig3"):
            done[f] = plot_fig23(s, out, f)
        elif f == "fig4":
            done[f] = plot_fig4(s, out)
        elif f == "fig5":
            done[f] = plot_fig5(s, out)
    return done


# --------------------------------------------------------------------- claims
def _mean(s: Summary, f: str, v: str, m: str, x: float) -> float:
    a = s.get(f, v, m, x)
    return float(a.mean()) if a.size else float("nan")


def _verdict(parts: dict[str, bool]) -> str:
    """All parts hold: confirmed; some: partly confirmed; none: refuted."""
    held = sum(parts.values())
    return "confirmed" if held == len(parts) else "partly confirmed" if held else "refuted"


def _parts_text(parts: dict[str, bool]) -> str:
    return "; ".join(f"{k}: {'yes' if v else 'no'}" for k, v in parts.items())


def claims(rows: list[dict[str, Any]]) -> list[dict[str, str]]:
    """Verdicts on C1-C5 from the measured numbers (only for figures present)."""
    s = summarise(rows)
    out: list[dict[str, str]] = []

    def add(cid: str, claim: str, verdict: str, numbers: str, figure: str) -> None:
        out.append(
            {"id": cid, "claim": claim, "verdict": verdict, "numbers": numbers, "figure": figure}
        )

    xs = s.xs("fig1", "lstd", "best_true_error")
    if xs and s.xs("fig1", "mc", "best_true_error"):
        lo, hi = xs[0], xs[-1]
        l_lo, m_lo = (
            _mean(s, "fig1", "lstd", "best_true_error", lo),
            _mean(s, "fig1", "mc", "best_true_error", lo),
        )
        l_hi, m_hi = (
            _mean(s, "fig1", "lstd", "best_true_error", hi),
            _mean(s, "fig1", "mc", "best_true_error", hi),
        )
        # "about the same": within 10% of the larger error with one trajectory
        tol = 0.1 * max(l_lo, m_lo)
        parts = {
            "LSTD worse with 1 trajectory": l_lo > m_lo,
            "about the same at the end": abs(l_hi - m_hi) <= tol,
            "LSTD lower at the end": l_hi < m_hi,
        }
        add(
            "C1",
            "LSTD worse than MC with very few expert samples; both converge to about the "
            "same error, LSTD slightly lower",
            _verdict(parts),
            f"mean best true error at {lo:g} trajectories: LSTD {l_lo:.3f}, MC {m_lo:.3f}; at "
            f"{hi:g}: LSTD {l_hi:.3f}, MC {m_hi:.3f} (about the same: within {tol:.3f}, 10% of "
            f"the larger error at {lo:g}); {_parts_text(parts)}",
            "fig1",
        )
        it_l = np.concatenate([s.get("fig1", "lstd", "best_iteration", x) for x in xs])
        it_m = np.concatenate(
            [s.get("fig1", "mc", "best_iteration", x) for x in s.xs("fig1", "mc", "best_iteration")]
        )
        share1 = float(np.mean(it_l == 1))
        med_m = float(np.median(it_m))
        parts = {
            "LSTD best at iteration 1 (>= 90% of runs)": share1 >= 0.9,
            "MC best after about 10 (median >= 10)": med_m >= 10,
        }
        add(
            "C2",
            "LSTD variant's best policy at iteration 1, MC variant's after about 10 or more",
            _verdict(parts),
            f"LSTD runs with best at iteration 1: {share1:.0%}; MC best iteration median "
            f"{med_m:g} (IQR {np.percentile(it_m, 25):g}-{np.percentile(it_m, 75):g}); "
            f"{_parts_text(parts)}",
            "fig1",
        )
    fig = "fig3" if s.xs("fig3", "mc", "balancing_steps") else "fig2"
    nx = s.xs(fig, "mc", "balancing_steps")
    if nx:

        def succ(v: str, x: float, m: str = "balancing_steps") -> float:
            a = s.get(fig, v, m, x)
            return float(np.mean(a >= SUCCESS)) if a.size else float("nan")

        eo = [succ("lstd_expert_only", x) for x in s.xs(fig, "lstd_expert_only", "balancing_steps")]
        eo_mean = float(np.nanmean(eo)) if eo else float("nan")
        mc_best = max(succ("mc", x) for x in nx)
        parts = {
            "D_E alone fails (<= 5% successes)": eo_mean <= 0.05,
            "MC succeeds from one trajectory (>= 50% at some N)": mc_best >= 0.5,
        }
        add(
            "C3",
            "pendulum: LSTD variant with D_E alone fails; MC variant succeeds from one expert "
            "trajectory",
            _verdict(parts),
            f"success share (3000 steps), LSTD with D_E only: {eo_mean:.0%} "
            f"(mean over N); MC variant: best over N {mc_best:.0%} (at N={nx[-1]:g}: "
            f"{succ('mc', nx[-1]):.0%}); {_parts_text(parts)}",
            fig,
        )
        lx = s.xs(fig, "lstd", "balancing_steps")
        allv = np.concatenate(
            [s.get(fig, v, "balancing_steps", x) for v in ("lstd", "mc") for x in lx]
        )
        middle = float(np.mean((allv > 300) & (allv < SUCCESS - 300))) if allv.size else np.nan
        top, low = succ("lstd", lx[-1]), succ("lstd", 200.0) if 200.0 in lx else float("nan")
        parts = {
            "no middle ground (at most 10% of runs between 300 and 2700 steps)": middle <= 0.1,
            "almost always with 3000 (>= 90%)": top >= 0.9,
            "sometimes with 200 (between 0 and 90%)": 0 < low < 0.9,
        }
        add(
            "C4",
            "all or nothing (about 3000 steps or an early fall); the share of successes grows "
            "with N: almost always with 3000, sometimes with 200",
            _verdict(parts),
            f"runs with 300-2700 steps (mean over the test episodes): {middle:.1%}; LSTD success "
            f"share at N={lx[-1]:g}: {top:.0%}, at N=200: {low:.0%}; {_parts_text(parts)}",
            fig,
        )
    if s.xs("fig4", "mc", "true_error") and s.xs("fig5", "lstd", "estimated_error"):
        it = s.xs("fig4", "mc", "true_error")
        gap = max(
            abs(
                _mean(s, "fig4", "mc", "true_error", x)
                - _mean(s, "fig4", "mc", "estimated_error", x)
            )
            for x in it
        )
        x5 = s.xs("fig5", "lstd", "estimated_error")
        est = _mean(s, "fig5", "lstd", "estimated_error", x5[-1])
        tru = _mean(s, "fig5", "lstd", "true_error", x5[-1])
        tru0 = _mean(s, "fig5", "lstd", "true_error", x5[0])
        # coincide / near zero: within 10% of the largest true error of the MC run
        scale = max(_mean(s, "fig4", "mc", "true_error", x) for x in it)
        tol = 0.1 * scale
        parts = {
            "MC estimate = true error (within tol)": gap <= tol,
            "LSTD estimate near zero (within tol)": est <= tol,
            "LSTD true error small (below its value at the fewest samples)": tru < tru0,
        }
        add(
            "C5",
            "MC variant's estimated and true errors coincide; LSTD variant's estimate is near "
            "zero (blind) although its true error is small",
            _verdict(parts),
            f"MC: max |estimated - true| over iterations {gap:.3f}; LSTD at {x5[-1]:g} "
            f"trajectories: estimated {est:.4f}, true {tru:.3f} (at {x5[0]:g}: true {tru0:.3f}); "
            f"tol {tol:.3f} (10% of the MC run's largest true error); {_parts_text(parts)}",
            "fig4, fig5",
        )
    return out


def write_report(rows: list[dict[str, Any]], out: Path, figures: list[str], meta: dict) -> Path:
    """``report.md``: a verdict table, the measured numbers and the figures."""
    verdicts = claims(rows)
    lines = [
        "# lstdmu reproduction of Klein, Geist & Pietquin (2011)",
        "",
        f"Runs per point: {meta.get('runs')}; base seed {meta.get('seed')}; "
        f"wall time {meta.get('wall_time_s', float('nan')):.0f} s; lstdmu {meta.get('version')}.",
        "Every setting is in `config.json`; every run's rows are in `results.csv` (long form).",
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
    notes = {
        "fig1": "Best policy by the true error (as in the paper). The middle panel is the choice "
        "a user without a simulator can make (lowest estimated error).",
        "fig2": "One run per N (run 0 of Fig. 3).",
        "fig3": "`balancing_steps` uses the policy with the lowest true error (Monte Carlo on the "
        "simulator, as the authors did). `balancing_steps_by_estimate` is what a user "
        "without a simulator gets. `balancing_steps_first` is pi^(1).",
        "fig4": "x = iteration; t is the criterion that produced policy j (none for pi^(0)).",
        "fig5": "Criteria of each run's best policy; t is the halting criterion at the end.",
    }
    for f in figures:
        if (out / f"{f}.png").exists():
            lines += [f"### {f}", "", notes.get(f, ""), "", f"![{f}]({f}.png)", ""]
    s = summarise(rows)
    for f, metric in (("fig1", "best_true_error"), ("fig3", "balancing_steps")):
        if f not in figures or not s.variants(f):
            continue
        lines += [
            f"### {f}: {metric} (mean ± std [95% CI])",
            "",
            "| x | " + " | ".join(LABELS[v] for v in s.variants(f)) + " |",
            "| --- |" + " --- |" * len(s.variants(f)),
        ]
        for x in s.xs(f, s.variants(f)[0], metric):
            cells = []
            for v in s.variants(f):
                a = s.get(f, v, metric, x)
                if not a.size:
                    cells.append("")
                    continue
                lo_ci, hi_ci = (
                    bootstrap_ci(a) if a.size > 2 and np.ptp(a) > 0 else (a.mean(), a.mean())
                )
                sd = a.std(ddof=1) if a.size > 1 else 0.0
                cells.append(f"{a.mean():.3f} ± {sd:.3f} [{lo_ci:.3f}, {hi_ci:.3f}]")
            lines.append(f"| {x:g} | " + " | ".join(cells) + " |")
        lines.append("")
    if "fig3" in figures and s.variants("fig3"):
        top = max(s.xs("fig3", s.variants("fig3")[0], "balancing_steps"))
        lines += [
            f"### Which policy a run returns (Fig. 3, N = {top:g}): share of runs balancing "
            "3000 steps",
            "",
            "The paper's figures pick each run's policy by its true error, which needs a "
            "simulator. Without one, a user picks by the estimated error (or takes pi^(1)).",
            "",
            "| variant | " + " | ".join(PICKS.values()) + " |",
            "| --- |" + " --- |" * len(PICKS),
        ]
        for v in s.variants("fig3"):
            cells = [f"{np.mean(s.get('fig3', v, m, top) >= SUCCESS):.0%}" for m in PICKS]
            lines.append(f"| {LABELS[v]} | " + " | ".join(cells) + " |")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
