"""The benchmark's outputs: ``results.csv`` (long form), ``report.md`` and the figures.

Every cell is a mean over seeds with a 95% bootstrap confidence interval of that
mean (percentile, 2000 resamples over seeds, seeded: the same rows give the same
report). "Wins" is the method of highest mean among those a batch-only user can run
(not the expert, not the simulator-using ones).
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .methods import (
    DEFAULT_METHOD,
    FINAL_ALWAYS,
    FINAL_METHOD,
    TRUE_FQI,
    abbeel_ng,
    knows_reward,
    label,
    needs_simulator,
)

COLUMNS = ("task", "setting", "method", "seed", "metric", "value", "note")


def write_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})


def read_csv(path: Path) -> list[dict[str, Any]]:
    with open(path, newline="") as fh:
        return [dict(r, seed=int(r["seed"]), value=float(r["value"])) for r in csv.DictReader(fh)]


def bootstrap_ci(values: np.ndarray, seed: int = 0, n: int = 2000) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean (``(v, v)`` for one value or all equal)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size < 2 or np.all(v == v[0]):
        m = float(v.mean()) if v.size else float("nan")
        return m, m
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(n, v.size))].mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def setting_key(setting: str) -> tuple:
    """``"N=3000,expert_steps=10"`` -> ``(3000.0, 10.0)`` (text where not a number)."""
    out = []
    for part in setting.split(","):
        v = part.partition("=")[2]
        try:
            out.append((0, float(v), ""))
        except ValueError:
            out.append((1, 0.0, v))
    return tuple(out)


class Table:
    """Rows indexed by ``(task, setting, method, metric) -> values over seeds``."""

    def __init__(self, rows: Sequence[dict[str, Any]]) -> None:
        self.values: dict[tuple[str, str, str, str], list[float]] = defaultdict(list)
        self.notes: dict[tuple[str, str, str], str] = {}
        self.order: dict[str, list[str]] = defaultdict(list)
        self.methods: dict[str, list[str]] = defaultdict(list)
        for r in rows:
            t, s, m = r["task"], r["setting"], r["method"]
            if s not in self.order[t]:
                self.order[t].append(s)
            if m not in self.methods[t]:
                self.methods[t].append(m)
            if r["metric"] == "failed":
                self.notes[(t, s, m)] = str(r.get("note", ""))
                continue
            self.values[(t, s, m, r["metric"])].append(float(r["value"]))

        for t in self.order:  # numeric order of the settings' values (N=500 before N=1000)
            self.order[t].sort(key=setting_key)

    def get(self, task: str, setting: str, method: str, metric: str) -> np.ndarray:
        return np.asarray(self.values.get((task, setting, method, metric), []), dtype=np.float64)

    def mean(self, task: str, setting: str, method: str, metric: str) -> float:
        v = self.get(task, setting, method, metric)
        return float(v.mean()) if v.size else float("nan")

    def cell(self, task: str, setting: str, method: str, metric: str, pct: bool) -> str:
        v = self.get(task, setting, method, metric)
        if not v.size:
            why = self.notes.get((task, setting, method))
            return "failed" if why else ""
        lo, hi = bootstrap_ci(v)
        f = (lambda x: f"{100 * x:.0f}%") if pct else (lambda x: f"{x:.3g}")
        return f"{f(v.mean())} [{f(lo)}, {f(hi)}]"


def _is_share(metric: str) -> bool:
    return metric in ("success",)


def winner(tab: Table, task: str, setting: str, metric: str) -> tuple[str, float]:
    """The batch-only method of highest mean ``metric`` (ties: the first listed)."""
    best, best_v = "", -np.inf
    for m in tab.methods[task]:
        if needs_simulator(m) or knows_reward(m) or m == "random":
            continue
        v = tab.mean(task, setting, m, metric)
        if np.isfinite(v) and v > best_v + 1e-12:
            best, best_v = m, v
    return best, best_v


def task_table(tab: Table, task: Any) -> list[str]:
    name, metric = task.name, task.metric
    settings = tab.order[name]
    pct = _is_share(metric)
    lines = [f"### {name}", "", f"{task.description}. Mean over seeds [95% bootstrap CI].", ""]
    lines.append("| method | " + " | ".join(settings) + " |")
    lines.append("|---|" + "---:|" * len(settings))
    for m in tab.methods[name]:
        cells = [tab.cell(name, s, m, metric, pct) for s in settings]
        if not any(cells):
            continue
        lines.append(f"| {label(m)} | " + " | ".join(cells) + " |")
    wins = []
    for s in settings:
        w, v = winner(tab, name, s, metric)
        wins.append(f"{s}: **{w}** ({100 * v:.0f}%)" if pct else f"{s}: **{w}** ({v:.3g})")
    lines += ["", "Best batch-only method (neither the expert nor a simulator): " + "; ".join(wins)
              + ".", ""]  # fmt: skip
    failed = sorted({(m, why) for (t, _, m), why in tab.notes.items() if t == name})
    if failed:
        lines.append("Failures (the method raised; counted in no mean):")
        lines += [f"- {m}: {why[:240]}" for m, why in failed[:12]]
        lines.append("")
    return lines


# ----------------------------------------------------------------------------- verdicts
def _fmt(v: float, pct: bool) -> str:
    return f"{100 * v:.0f}%" if pct else f"{v:.1f}"


def verdicts(tab: Table) -> list[str]:
    """The targets of issue 9, item 6, each met or missed with the numbers."""
    d = DEFAULT_METHOD
    lines = ["## Targets (issue 9, item 6)", "",
             f"The simulator-free default is `{d}` (`DEFAULT_ESTIMATOR`, `DEFAULT_SELECT`).", "",
             "| target | measured | verdict |", "|---|---|---|"]  # fmt: skip

    def row(target: str, value: float, ok: bool, detail: str) -> None:
        verdict = "met" if ok else "**missed**"
        lines.append(f"| {target} | {detail} | {verdict} |")

    p = "pendulum"
    for n, goal in ((3000, 0.9), (500, 0.6)):
        s = f"N={n},expert_steps=100"
        v = tab.mean(p, s, d, "success")
        if np.isfinite(v):
            row(
                f"pendulum N = {n}: default >= {goal:.0%} successes",
                v,
                v >= goal,
                f"{v:.0%} ({'+' if v >= goal else ''}{100 * (v - goal):.0f} points)",
            )
    v = tab.mean("cartpole", "expert_episodes=10", d, "return")
    if np.isfinite(v):
        row(
            "CartPole, 10 expert episodes: default >= 475", v, v >= 475, f"{v:.1f} ({v - 475:+.1f})"
        )
    for k in (10, 20, 50):
        s = f"N=3000,expert_steps={k}"
        v, b = tab.mean(p, s, d, "success"), tab.mean(p, s, "bc", "success")
        if np.isfinite(v):
            bc = "failed (single action)" if not np.isfinite(b) else f"{b:.0%}"
            ok = v > b if np.isfinite(b) else v > 0
            row(f"pendulum, {k} expert steps: default beats BC", v, ok, f"default {v:.0%}, BC {bc}")
    for task in ("transfer-pendulum", "transfer-cartpole", "transfer-mountaincar"):
        for s in tab.order.get(task, []):
            metric = "success" if task == "transfer-pendulum" else "return"
            pct = metric == "success"
            r = tab.mean(task, s, "reward:" + d.split(":", 1)[1], metric)
            b = tab.mean(task, s, "bc carried over", metric)
            if np.isfinite(r) and np.isfinite(b):
                row(
                    f"{task} ({s}): learnt reward beats BC carried over",
                    r,
                    r > b,
                    f"reward re-solved {_fmt(r, pct)}, BC carried over {_fmt(b, pct)}",
                )
    lines.append("")
    return lines


def bc_losses(tab: Table, tasks: dict[str, Any]) -> list[str]:
    """Every (task, setting) where BC's mean beats the default's."""
    out = []
    for name, task in tasks.items():
        bc = "bc" if "bc" in tab.methods[name] else "bc carried over"
        d = (
            DEFAULT_METHOD
            if task.family == "standard" or name == "noisy-expert"
            else ("reward:" + DEFAULT_METHOD.split(":", 1)[1])
        )
        pct = _is_share(task.metric)
        for s in tab.order[name]:
            b, v = tab.mean(name, s, bc, task.metric), tab.mean(name, s, d, task.metric)
            if np.isfinite(b) and np.isfinite(v) and b > v:
                out.append(f"- {name} ({s}): BC {_fmt(b, pct)} against lstdmu's default "
                           f"{_fmt(v, pct)}")  # fmt: skip
    return out


def best_defaults(tab: Table, tasks: dict[str, Any]) -> list[str]:
    """Each (estimator, rule)'s mean rank over the standard tasks' settings (1 = best)."""
    from lstdmu.irl import ESTIMATORS, SELECTION_RULES

    combos = [abbeel_ng(e, r) for e in ESTIMATORS for r in SELECTION_RULES]
    ranks: dict[str, list[float]] = defaultdict(list)
    wins: dict[str, int] = defaultdict(int)
    for name, task in tasks.items():
        if task.family != "standard":
            continue
        for s in tab.order[name]:
            vals = np.array([tab.mean(name, s, c, task.metric) for c in combos])
            if not np.all(np.isfinite(vals)):
                continue
            order = (-vals).argsort(kind="stable")
            r = np.empty(len(vals))
            r[order] = np.arange(1, len(vals) + 1)
            for v in np.unique(vals):  # ties share their mean rank
                r[vals == v] = r[vals == v].mean()
            for c, ri in zip(combos, r, strict=True):
                ranks[c].append(float(ri))
            for c in np.array(combos)[vals >= vals.max() - 1e-12]:
                wins[str(c)] += 1
    lines = ["| estimator:rule | mean rank (1 = best) | settings where it is (jointly) best |",
             "|---|---:|---:|"]  # fmt: skip
    for c in sorted(ranks, key=lambda c: np.mean(ranks[c])):
        lines.append(f"| {label(c)} | {np.mean(ranks[c]):.2f} | {wins[c]} of {len(ranks[c])} |")
    return lines


def when_to_use(tab: Table, tasks: dict[str, Any]) -> list[str]:
    """A paragraph from the numbers: where BC, the default, another lstdmu method wins."""
    bc_wins, lstdmu_wins, ties = [], [], []
    for name, task in tasks.items():
        bc = "bc" if "bc" in tab.methods[name] else "bc carried over"
        pct = _is_share(task.metric)
        for s in tab.order[name]:
            b = tab.mean(name, s, bc, task.metric)
            cands = [
                m
                for m in tab.methods[name]
                if not needs_simulator(m)
                and not knows_reward(m)
                and m not in ("random", bc)
                and not m.startswith("bc")
                and not is_peer(m)
            ]
            vals = {m: tab.mean(name, s, m, task.metric) for m in cands}
            vals = {m: v for m, v in vals.items() if np.isfinite(v)}
            if not vals:
                continue
            m, v = max(vals.items(), key=lambda kv: kv[1])
            where = f"{name} {s}"
            if not np.isfinite(b) or v > b + 1e-9:
                lstdmu_wins.append(
                    f"{where} ({m} {_fmt(v, pct)} vs BC "
                    f"{'failed' if not np.isfinite(b) else _fmt(b, pct)})"
                )
            elif b > v + 1e-9:
                bc_wins.append(f"{where} (BC {_fmt(b, pct)} vs best lstdmu {m} {_fmt(v, pct)})")
            else:
                ties.append(where)
    out = [f"Behaviour cloning is better than every lstdmu method in {len(bc_wins)} settings, "
           f"some lstdmu method is better than BC in {len(lstdmu_wins)} and they tie in "
           f"{len(ties)}. BC wins: " + ("; ".join(bc_wins) or "nowhere") + ". lstdmu wins: "
           + ("; ".join(lstdmu_wins) or "nowhere") + "."]  # fmt: skip
    return out


# ----------------------------------------------------------------------------- peers
PEER_PREFIX = "peer:"
# the peers' rows of benchmarks/peers, and lstdmu's methods they are compared with
PEER_BASELINES = (DEFAULT_METHOD, "bc")


def is_peer(method: str) -> bool:
    """A method of another library (``benchmarks/peers``), not lstdmu's."""
    return method.startswith(PEER_PREFIX)


def read_peers(path: Path) -> list[dict[str, Any]] | str:
    """The rows of a peers' CSV (``python -m benchmarks.peers run``), or what is wrong."""
    if not path.is_file():
        return f"expected a CSV of python -m benchmarks.peers run, got no file at {path}"
    with open(path, newline="") as fh:
        head = next(csv.reader(fh), [])
    if tuple(head) != COLUMNS:
        return f"{path}: expected the columns {','.join(COLUMNS)}, got {','.join(head)}"
    try:
        rows = read_csv(path)
    except (ValueError, KeyError) as exc:
        return f"{path}: expected integer seeds and numeric values, got {exc}"
    bad = sorted({r["method"] for r in rows if not is_peer(r["method"])})
    if bad:
        return f"{path}: expected methods named {PEER_PREFIX}..., got {', '.join(bad)}"
    return rows


def peers_section(rows: Sequence[dict[str, Any]], tasks: dict[str, Any]) -> list[str]:
    """Per task with peer rows: the peers beside lstdmu's default and BC, each cell over
    the seeds the peers were run on (the same batches and evaluation seeds)."""
    lines: list[str] = []
    for name, task in tasks.items():
        seeds = {r["seed"] for r in rows if r["task"] == name and is_peer(r["method"])}
        if not seeds:
            continue
        sub = [r for r in rows if r["task"] == name and r["seed"] in seeds]
        tab = Table(sub)
        methods = [m for m in PEER_BASELINES if m in tab.methods[name]]
        methods += [m for m in tab.methods[name] if is_peer(m)]
        if not lines:
            lines = ["## Peers: other libraries' behaviour cloning on the same data (issue 21)",
                     "", "Rows of `python -m benchmarks.peers run` (imitation and d3rlpy, from "
                     "their own venv): the same batches and evaluation seeds as lstdmu's "
                     "methods; each cell over the seeds the peers were run on. CQL is offline "
                     "RL and sees the environment's rewards; the others do not.", ""]  # fmt: skip
        pct = _is_share(task.metric)
        lines += [f"### peers: {name} ({task.metric}, {len(seeds)} seeds)", "",
                  "| setting | " + " | ".join(label(m) for m in methods) + " |",
                  "|---|" + "---:|" * len(methods)]  # fmt: skip
        for s in tab.order[name]:
            cells = [tab.cell(name, s, m, task.metric, pct) or "-" for m in methods]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


# ----------------------------------------------------------------------------- transfer
TRUE = "reward:true"
BC_CARRIED = "bc carried over"
# the reward of each algorithm shown in the summary (Abbeel & Ng's: the default pick's)
SUMMARY_REWARDS = ("reward:" + DEFAULT_METHOD.split(":", 1)[1], "reward:scirl", "reward:csi",
                   "reward:mwal")  # fmt: skip


def share(tab: Table, task: str, setting: str, method: str, metric: str) -> float:
    """A method's mean as a share of the target's range: 0 = random, 1 = the target's
    expert (NaN when they are equal)."""
    e, r = tab.mean(task, setting, "expert", metric), tab.mean(task, setting, "random", metric)
    v = tab.mean(task, setting, method, metric)
    return (v - r) / (e - r) if np.isfinite(e - r) and abs(e - r) > 1e-12 else float("nan")


def _pct(v: float) -> str:
    return f"{round(100 * v) + 0}%" if np.isfinite(v) else "-"  # + 0: no "-0%"


def _rewards(tab: Table, task: str) -> list[str]:
    return [m for m in tab.methods[task] if m.startswith("reward:") and m != TRUE]


def reward_ranking(tab: Table, tasks: dict[str, Any]) -> list[tuple[str, float, float]]:
    """The re-solved rewards by mean share over the transfer tasks that break the expert's
    actions (those run on every one of them; cells with shares), best first:
    ``[(method, mean, worst), ...]``."""
    from . import BREAKS

    cells = [(n, s) for n, t in tasks.items() if t.change == BREAKS for s in tab.order[n]]
    if not cells:
        return []
    common = set.intersection(*(set(_rewards(tab, n)) for n, _ in cells))
    out = []
    for m in sorted(common):
        v = np.array([share(tab, n, s, m, tasks[n].metric) for n, s in cells])
        v = v[np.isfinite(v)]  # a cell where the expert ties random has no shares
        if v.size:
            out.append((m, float(v.mean()), float(v.min())))
    return sorted(out, key=lambda x: (-x[1], -x[2]))


def recommended_rewards(tab: Table, tasks: dict[str, Any], tie: float = 0.02) -> list[tuple]:
    """The best of :func:`reward_ranking` and every one within ``tie`` of its mean share."""
    ranking = reward_ranking(tab, tasks)
    return [r for r in ranking if r[1] >= ranking[0][1] - tie] if ranking else []


def transfer_section(tab: Table, tasks: dict[str, Any]) -> list[str]:
    """The decomposition of issue 18: per transfer task, each re-solved reward's gap to
    the target's expert split into solver (expert - true reward re-solved) and reward
    (true reward re-solved - learnt reward re-solved), and whether a reward beats BC."""
    present = {n: t for n, t in tasks.items() if t.change and tab.order.get(n)}
    if not present:
        return []
    lines = [
        "## Transfer: the reward re-solved against BC carried over (issue 18)",
        "",
        "Each algorithm learns on the source dynamics; its reward is re-solved by LSPI "
        "(`lstdmu.solve`) on a random batch of the target dynamics (no new expert data) and "
        "compared with behaviour cloning carried over unchanged. `reward:true` is the same "
        "solver on the same batch and features with the true rewards: the solver's ceiling. "
        "Shares: 0% = random, 100% = the target's expert (means over seeds; the raw values "
        "with 95% CIs are in the task tables below). Each gap (expert - learnt reward "
        "re-solved) = **solver** (expert - true reward re-solved) + **reward** (true reward "
        "re-solved - learnt reward re-solved); a negative reward part: the learnt reward "
        "does better than the true one with this solver.",
        "",
    ]
    head = ["task", "change", "BC carried over", "true reward re-solved"]
    head += [m.split(":", 1)[1] + " reward" for m in SUMMARY_REWARDS] + ["best learnt reward"]
    lines += ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2)]
    verdicts_ = []
    for n, t in present.items():
        for s in tab.order[n]:
            f = lambda m, n=n, s=s, t=t: share(tab, n, s, m, t.metric)  # noqa: E731
            rewards = {m: f(m) for m in _rewards(tab, n)}
            rewards = {m: v for m, v in rewards.items() if np.isfinite(v)}
            best, bv = max(rewards.items(), key=lambda kv: kv[1]) if rewards else ("", np.nan)
            cells = [f"{n} ({s})", t.change, _pct(f(BC_CARRIED)), _pct(f(TRUE))]
            cells += [_pct(f(m)) for m in SUMMARY_REWARDS]
            cells.append(f"{best.split(':', 1)[1]} {_pct(bv)}" if best else "-")
            lines.append("| " + " | ".join(cells) + " |")
            b, c = f(BC_CARRIED), f(TRUE)
            if not best:
                continue
            if bv > b + 1e-9:
                why = (f"**{n}**: the best learnt reward ({best}, {_pct(bv)}) beats BC carried "
                       f"over ({_pct(b)}) by {100 * (bv - b):.0f} points")  # fmt: skip
            elif c <= b + 0.05:
                why = (f"**{n}**: no learnt reward beats BC carried over ({_pct(b)}; best "
                       f"{best} {_pct(bv)}): the solver's ceiling, even the true reward "
                       f"re-solved reaches {_pct(c)}")  # fmt: skip
            else:
                why = (f"**{n}**: no learnt reward beats BC carried over ({_pct(b)}; best "
                       f"{best} {_pct(bv)}) though the true reward re-solved reaches "
                       f"{_pct(c)}: the reward")  # fmt: skip
            verdicts_.append(why + ".")
    lines += [""] + [f"- {v}" for v in verdicts_] + [""]
    older = [n for n in present if not set(SUMMARY_REWARDS[1:]) & set(tab.methods[n])]
    if older:
        lines += [f"The rows of {', '.join(older)} are from a run before issue 18: there "
                  "`scirl` and `csi` were fitted with the target batch as theirs (SCIRL's reward "
                  "depends on `D_E` alone, so its row is its reward re-solved; CSI's is not), and "
                  "no `reward:<algorithm>` rows exist (`-` above). `python -m benchmarks.quality "
                  "--tasks NAME --merge` brings them up to date.", ""]  # fmt: skip
    best = recommended_rewards(tab, tasks)
    if best:
        lines += ["Over the changes that break the expert's actions, the re-solved rewards of "
                  "highest mean share (within 2 points of the best): "
                  + "; ".join(f"`{m}` {_pct(mean)} of the target's expert on average, "
                              f"{_pct(worst)} at worst" for m, mean, worst in best)
                  + ".", ""]  # fmt: skip
    for n, t in present.items():
        for s in tab.order[n]:
            e, c = tab.mean(n, s, "expert", t.metric), tab.mean(n, s, TRUE, t.metric)
            lines += [f"### decomposition: {n} ({s})", "",
                      f"Expert of the target {e:.3g}; true reward re-solved {c:.3g} "
                      f"(`{t.metric}`; the solver's gap "
                      f"{_pct(1 - share(tab, n, s, TRUE, t.metric))} of the range).", "",
                      "| re-solved reward | share of the expert | gap | of which solver | "
                      "of which reward |", "|---|---:|---:|---:|---:|"]  # fmt: skip
            solver_gap = 1 - share(tab, n, s, TRUE, t.metric)
            for r in _rewards(tab, n) + [BC_CARRIED]:
                v = share(tab, n, s, r, t.metric)
                if not np.isfinite(v):
                    continue
                extra = ("(not re-solved: the clone, for comparison)" if r == BC_CARRIED
                         else _pct(solver_gap))  # fmt: skip
                rest = _pct(share(tab, n, s, TRUE, t.metric) - v) if r != BC_CARRIED else ""
                lines.append(f"| {r} | {_pct(v)} | {_pct(1 - v)} | {extra} | {rest} |")
            lines.append("")
    return lines


def transfer_targets(tab: Table, tasks: dict[str, Any]) -> list[str]:
    """Issue 18's target: on the reversed motor and the moved wall, the recommended
    reward re-solved >= 90% of the target's expert while BC carried over stays near 0
    (for each reward of :func:`recommended_rewards`: the best by mean share and those
    tied with it)."""
    best = recommended_rewards(tab, tasks)
    if not best:
        return []
    lines = ["| target (issue 18) | measured | verdict |", "|---|---|---|"]
    for m, _, _ in best:
        for n in ("transfer-pendulum-reversed", "transfer-grid"):
            for s in tab.order.get(n, []):
                v, b = (share(tab, n, s, x, tasks[n].metric) for x in (m, BC_CARRIED))
                ok = v >= 0.9 and b <= 0.1
                lines.append(f"| {n}: `{m}` re-solved >= 90% of the expert, BC carried over "
                             f"<= 10% | {_pct(v)}, BC {_pct(b)} | "
                             f"{'met' if ok else '**missed**'} |")  # fmt: skip
    return lines + [""]


# ----------------------------------------------------------------------------- figures
def figures(tab: Table, tasks: dict[str, Any], out: Path) -> list[Path]:
    """Metric vs expert data, a panel per task, CI bands: the default, BC, the expert,
    the best rule of each estimator and the other algorithms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [t for t in tasks.values() if t.x and tab.order[t.name]]
    if not curves:
        return []
    fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.8), squeeze=False)
    shown = ["expert", "bc", DEFAULT_METHOD, abbeel_ng("lstd", "estimate"),
             abbeel_ng("averager", "agreement"), "scirl", "csi", "mwal", "lpal"]  # fmt: skip
    for ax, task in zip(axes[0], curves, strict=False):
        settings = tab.order[task.name]
        groups: dict[str, list[tuple[float, str]]] = defaultdict(list)
        for s in settings:
            kv = dict(p.split("=") for p in s.split(","))
            rest = ",".join(f"{k}={v}" for k, v in kv.items() if k != task.x)
            groups[rest].append((float(kv[task.x]), s))
        # the series with the most points (pendulum: N = 3000, expert steps vary)
        rest, pts = max(groups.items(), key=lambda kv: len(kv[1]))
        pts.sort()
        xs = [x for x, _ in pts]
        for m in shown:
            if m not in tab.methods[task.name]:
                continue
            vals = [tab.get(task.name, s, m, task.metric) for _, s in pts]
            if not all(v.size for v in vals):
                continue
            mean = np.array([v.mean() for v in vals])
            ci = np.array([bootstrap_ci(v) for v in vals])
            style = dict(lw=2.5) if m == DEFAULT_METHOD else dict(lw=1.2)
            ax.plot(xs, mean, marker="o", ms=3, label=label(m), **style)
            ax.fill_between(xs, ci[:, 0], ci[:, 1], alpha=0.15)
        ax.set_xscale("log")
        ax.set_xlabel(task.x.replace("_", " ") + (f" ({rest})" if rest else ""))
        ax.set_ylabel(task.metric)
        ax.set_title(task.name)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=6, loc="best")
    fig.suptitle("Quality vs expert data (mean over seeds, 95% bootstrap CI bands)")
    fig.tight_layout()
    paths = []
    for ext in ("png",):
        p = out / f"quality.{ext}"
        fig.savefig(p, dpi=110, metadata={"Software": None} if ext == "png" else None)
        paths.append(p)
    plt.close(fig)
    return paths


# ----------------------------------------------------------------------------- report
def control_section(tab: Table, tasks: dict[str, Any]) -> list[str]:
    """Issue 21's decomposition on the standard tasks that have ``reward:true`` rows: the
    default's gap to the expert = solver (expert - true reward re-solved) + reward (true
    reward re-solved - the default), once with LSPI (the loop's solver) and once with
    fitted Q-iteration (the default's reward re-solved by FQI, kept by agreement)."""
    present = [
        n
        for n, t in tasks.items()
        if t.family == "standard"
        and not t.change
        and TRUE in tab.methods.get(n, [])
        and TRUE_FQI in tab.methods.get(n, [])
    ]
    if not present:
        return []
    lines = ["## Solver and reward on the standard tasks (issue 21)", "",
             "The default's gap to the expert split into **solver** (expert - the true reward "
             "re-solved by the same solver, features and batch: the solver's ceiling) and "
             "**reward** (that ceiling - the learnt reward solved by it), for LSPI (the loop's "
             f"solver: `{DEFAULT_METHOD}`, `{TRUE}`) and fitted Q-iteration (`{FINAL_METHOD}`: "
             "the default's reward re-solved by FQI, kept as `lstdmu learn --final-solver fqi` "
             "keeps it, if its feature expectation by the loop's estimator is at least as "
             f"near the expert's; `{TRUE_FQI}`); unguarded: that re-solve always handed over "
             f"(`{FINAL_ALWAYS}`). Means over seeds.", "",
             "| task | setting | expert | BC | default (LSPI) | solver / reward | true reward, "
             "LSPI | default + FQI | unguarded | solver / reward | true reward, FQI |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for n in present:
        metric = tasks[n].metric
        pct = _is_share(metric)
        for s in tab.order[n]:
            v = {m: tab.mean(n, s, m, metric) for m in
                 ("expert", "bc", DEFAULT_METHOD, TRUE, FINAL_METHOD, FINAL_ALWAYS,
                  TRUE_FQI)}  # fmt: skip
            e = v["expert"]
            split_lspi = f"{_fmt(e - v[TRUE], pct)} / {_fmt(v[TRUE] - v[DEFAULT_METHOD], pct)}"
            split_fqi = (f"{_fmt(e - v[TRUE_FQI], pct)} / "
                         f"{_fmt(v[TRUE_FQI] - v[FINAL_METHOD], pct)}")  # fmt: skip
            lines.append(f"| {n} | {s} | {_fmt(e, pct)} | {_fmt(v['bc'], pct)} | "
                         f"{_fmt(v[DEFAULT_METHOD], pct)} | {split_lspi} | {_fmt(v[TRUE], pct)} "
                         f"| {_fmt(v[FINAL_METHOD], pct)} | {_fmt(v[FINAL_ALWAYS], pct)} "
                         f"| {split_fqi} | "
                         f"{_fmt(v[TRUE_FQI], pct)} |")  # fmt: skip
    return lines + [""]


def write_report(
    rows: Sequence[dict[str, Any]], tasks: dict[str, Any], out: Path, *, seeds: int,
    seconds: float, command: str, cuts: Sequence[str] = (), timing: dict[str, float] | None = None,
) -> Path:  # fmt: skip
    tab = Table(rows)
    present = {k: t for k, t in tasks.items() if tab.order.get(k)}
    lines = [
        "# Quality benchmark",
        "",
        f"Generated by `{command}` ({seeds} seeds; {seconds:.0f} s wall time on this "
        "machine, 2 cores, shared with other jobs). Every method of every task meets the "
        "same evaluation seeds; cells are means over seeds with 95% bootstrap CIs. "
        "Methods marked *(needs a simulator)* use it to choose; `expert` is a reference. "
        "`results.csv` has every value (long form); `quality.png` the curves.",
        "",
    ]
    if timing:
        lines += [
            "Job time per task (sum over seeds, seconds): "
            + ", ".join(f"{k} {v:.0f}" for k, v in sorted(timing.items(), key=lambda kv: -kv[1]))
            + ".",
            "",
        ]
    if cuts:
        lines += ["Sizes cut for the time budget (and where):", ""]
        lines += [f"- {c}" for c in cuts] + [""]
    lines += verdicts(tab)
    lines += transfer_targets(tab, present)
    losses = bc_losses(tab, present)
    lines += ["## Where lstdmu's default loses to behaviour cloning", ""]
    lines += losses if losses else ["Nowhere in this run."]
    lines += ["", "## When to use which", ""] + when_to_use(tab, present)
    lines += ["", "## Which estimator and rule (ranks over the standard tasks)", ""]
    lines += best_defaults(tab, present) + [""]
    lines += control_section(tab, present)
    lines += transfer_section(tab, present)
    lines += peers_section(rows, present)
    lines += ["## Tables", ""]
    for t in present.values():
        lines += task_table(tab, t)
    lines += ["![quality vs expert data](quality.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
