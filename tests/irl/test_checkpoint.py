"""Resumable fitting in the library (``lstdmu.fit(..., checkpoint_dir=...)``): a fit
stopped after k steps and run again gives every array an uninterrupted fit gives, solves
only what was not saved, refuses another run's folder, and resumes checkpoints written
by earlier versions."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import lstdmu
from lstdmu.irl import (
    CSI,
    MWAL,
    SCIRL,
    ApprenticeshipLearner,
    BatchProblem,
    CheckpointError,
    FitStep,
    LSPISolver,
    fit,
)
from lstdmu.irl.checkpoint import settings_digest
from lstdmu.irl.solvers import KernelSolver
from lstdmu.policies.serialize import load_policy
from tests.helpers import grid_problem

DATA = Path(__file__).resolve().parents[1] / "data"
# a ridge of 0.1 on 25 one-hot features is large; it is the same in every fit compared
pytestmark = pytest.mark.filterwarnings("ignore::lstdmu.RidgeDominatesWarning")


class Stop(Exception):
    """Raised from ``on_step``: the fit is stopped there, as Ctrl-C would."""


@pytest.fixture(scope="module")
def problem(grid):
    return grid_problem(grid, 200, 1500)


LEARNERS = {
    "projection": lambda p: ApprenticeshipLearner.from_problem(
        p, method="projection", max_iter=5, eps=0.0
    ),
    "max_margin": lambda p: ApprenticeshipLearner.from_problem(
        p, method="max_margin", max_iter=4, eps=0.0
    ),
    "averager": lambda p: ApprenticeshipLearner.from_problem(
        p, max_iter=4, eps=0.0, estimator="averager", select="agreement"
    ),
    "kernel": lambda p: ApprenticeshipLearner.from_problem(
        BatchProblem(
            expert=p.expert,
            data=p.data,
            phi=p.phi,
            psi_sa=p.psi_sa,
            gamma=0.9,
            solver="kernel",
            solver_options={"tabular": True},
        ),  # fmt: skip
        max_iter=4,
        eps=0.0,
    ),
    "mwal": lambda p: MWAL.from_problem(p, n_iter=4),
}


def stop_after(k: int, seen: list[FitStep]):
    def on_step(step: FitStep) -> None:
        seen.append(step)
        if step.index + 1 == k:
            raise Stop

    return on_step


def folder_contents(folder: Path) -> dict[str, object]:
    """Every file of an output folder: JSON as data, ``.npz`` as its arrays."""
    out: dict[str, object] = {}
    for path in sorted(folder.rglob("*")):
        name = str(path.relative_to(folder))
        if path.suffix == ".json":
            out[name] = json.loads(path.read_text())
        elif path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                out[name] = {k: z[k] for k in z.files}
    return out


def assert_same_folders(a: Path, b: Path, skip: tuple[str, ...] = ()) -> None:
    fa, fb = folder_contents(a), folder_contents(b)
    fa = {k: v for k, v in fa.items() if not k.startswith(skip)}
    fb = {k: v for k, v in fb.items() if not k.startswith(skip)}
    assert sorted(fa) == sorted(fb)
    for name, x in fa.items():
        y = fb[name]
        if isinstance(x, dict) and all(isinstance(v, np.ndarray) for v in x.values()):
            assert sorted(x) == sorted(y), name
            for key in x:
                assert x[key].dtype == y[key].dtype, (name, key)
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{name}:{key}")
        else:
            assert x == y, name


def assert_same_learners(a, b) -> None:
    """The fitted results, array for array (records, expert's mu, reward, policy)."""
    ra, rb = getattr(a, "result_", None), getattr(b, "result_", None)
    if ra is not None and hasattr(ra, "records"):
        assert len(ra.records) == len(rb.records)
        for x, y in zip(ra.records, rb.records, strict=True):
            np.testing.assert_array_equal(x.mu, y.mu)
            assert (x.theta is None) == (y.theta is None)
            if x.theta is not None:
                np.testing.assert_array_equal(x.theta, y.theta)
            np.testing.assert_array_equal(x.t, y.t)
            assert x.estimated_error == y.estimated_error
            assert_same_actions(x.policy, y.policy)
        np.testing.assert_array_equal(ra.mu_expert, rb.mu_expert)
        assert ra.picks == rb.picks
    np.testing.assert_array_equal(a.reward_.theta, b.reward_.theta)
    assert_same_actions(a.policy_, b.policy_)


def assert_same_actions(a, b) -> None:
    """The same action in every cell (a mixture: the same weights and components)."""
    if hasattr(a, "components"):
        np.testing.assert_array_equal(a.weights, b.weights)
        for x, y in zip(a.components, b.components, strict=True):
            assert_same_actions(x, y)
        return
    np.testing.assert_array_equal(a(np.arange(25)), b(np.arange(25)))


def count_solves(monkeypatch) -> list[int]:
    """Every real solve of an LSPI or kernel solver, counted (the replay calls them)."""
    calls = [0]
    for cls in (LSPISolver, KernelSolver):
        for name in ("solve", "solve_self_loop"):
            real = getattr(cls, name, None)
            if real is None:
                continue

            def counted(self, reward, _real=real):
                calls[0] += 1
                return _real(self, reward)

            monkeypatch.setattr(cls, name, counted)
    return calls


@pytest.mark.parametrize("name", sorted(LEARNERS))
def test_a_stopped_fit_resumes_to_the_uninterrupted_result(problem, tmp_path, monkeypatch, name):
    make = LEARNERS[name]
    calls = count_solves(monkeypatch)
    whole = fit(make(problem), problem, checkpoint_dir=tmp_path / "whole")
    total = calls[0]
    plain = make(problem).fit(problem.expert)
    assert_same_learners(whole, plain)  # a checkpointed fit is the plain fit
    k = 3
    seen: list[FitStep] = []
    with pytest.raises(Stop):
        fit(make(problem), problem, checkpoint_dir=tmp_path / "run", on_step=stop_after(k, seen))
    assert [s.index for s in seen] == list(range(k)) and not any(s.replayed for s in seen)
    assert not (tmp_path / "run" / "policy.json").exists()  # stopped before the outputs
    calls[0] = 0
    steps: list[FitStep] = []
    resumed = fit(make(problem), problem, checkpoint_dir=tmp_path / "run", on_step=steps.append)
    assert [s.replayed for s in steps[:k]] == [True] * k
    assert not any(s.replayed for s in steps[k:])
    first = 1 if name != "mwal" else 0  # pi^(0) of apprenticeship learning is no solve
    assert calls[0] == total - (k - first)  # the saved steps were not solved again
    assert_same_learners(resumed, whole)
    assert_same_folders(tmp_path / "run", tmp_path / "whole")


def test_a_fit_resumed_with_a_larger_max_iter_goes_on(problem, tmp_path, monkeypatch):
    calls = count_solves(monkeypatch)
    fit(ApprenticeshipLearner.from_problem(problem, max_iter=2, eps=0.0), problem, tmp_path / "r")
    calls[0] = 0
    longer = ApprenticeshipLearner.from_problem(problem, max_iter=5, eps=0.0)
    fit(longer, problem, tmp_path / "r")
    assert calls[0] == 3  # iterations 3, 4 and 5 only
    want = ApprenticeshipLearner.from_problem(problem, max_iter=5, eps=0.0).fit(problem.expert)
    assert_same_learners(longer, want)


@pytest.mark.parametrize("cls", [SCIRL, CSI])
def test_a_state_action_or_self_loop_solve_is_replayed(problem, tmp_path, cls):
    """With the kernel solver SCIRL's and CSI's solves go through it (``solve_self_loop``,
    ``solve_state_action``, a theta of its own length): saved, and replayed."""
    kernel = BatchProblem(expert=problem.expert, data=problem.data, phi=problem.phi,
                          psi_sa=problem.psi_sa, gamma=0.9, solver="kernel")  # fmt: skip
    options = {"n_iter": 3} if cls is SCIRL else {}
    first: list[FitStep] = []
    whole = fit(cls.from_problem(kernel, **options), kernel, tmp_path / "r", on_step=first.append)
    again: list[FitStep] = []
    resumed = fit(cls.from_problem(kernel, **options), kernel, tmp_path / "r", on_step=again.append)
    assert first and not any(s.replayed for s in first)
    assert len(again) == len(first) and all(s.replayed for s in again)
    assert_same_learners(resumed, whole)
    assert_same_learners(whole, cls.from_problem(kernel, **options).fit(kernel.expert))


def test_learners_without_steps_are_fitted_again_to_the_same_result(problem, tmp_path):
    for _ in range(2):  # the second run finds the folder of the first
        got = fit(SCIRL.from_problem(problem, n_iter=3), problem, tmp_path / "s")
    want = SCIRL.from_problem(problem, n_iter=3).fit(problem.expert)
    np.testing.assert_array_equal(got.reward_.theta, want.reward_.theta)
    assert (tmp_path / "s" / "policy.json").exists() and (tmp_path / "s" / "reward.json").exists()


def test_another_runs_folder_is_refused_and_fresh_starts_over(problem, tmp_path):
    with pytest.raises(Stop):
        fit(LEARNERS["projection"](problem), problem, tmp_path / "r", on_step=stop_after(2, []))
    other = ApprenticeshipLearner.from_problem(problem, max_iter=5, eps=0.0, method="max_margin")
    with pytest.raises(CheckpointError, match="other data or settings"):
        fit(other, problem, tmp_path / "r")
    steps: list[FitStep] = []
    fit(other, problem, tmp_path / "r", fresh=True, on_step=steps.append)
    assert steps and not any(s.replayed for s in steps)
    want = ApprenticeshipLearner.from_problem(problem, max_iter=5, eps=0.0, method="max_margin")
    assert_same_learners(other, want.fit(problem.expert))


def test_an_edited_checkpoint_is_refused(problem, tmp_path):
    with pytest.raises(Stop):
        fit(LEARNERS["projection"](problem), problem, tmp_path / "r", on_step=stop_after(3, []))
    path = tmp_path / "r" / "checkpoint.json"
    state = json.loads(path.read_text())
    state["iterations"][1]["estimated_error"] = 0.0
    path.write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match="content_sha256"):
        fit(LEARNERS["projection"](problem), problem, tmp_path / "r")


def test_fit_without_a_folder_reports_every_iteration(problem):
    steps: list[FitStep] = []
    learner = fit(LEARNERS["projection"](problem), problem, on_step=steps.append)
    assert [s.index for s in steps] == list(range(len(learner.result_.records)))
    assert steps[0].total == 6 and not any(s.replayed for s in steps)
    assert lstdmu.fit is fit


def test_fit_shows_the_learners_bar_unless_something_follows_the_loop(problem, tmp_path,
                                                                     monkeypatch):  # fmt: skip
    """``verbose=None``: fit's own bookkeeping callback leaves the learner's bar on (shown on
    a terminal); an ``on_step`` (the CLI draws its bar from it) or ``verbose=False`` turns
    it off."""
    from lstdmu.irl import abbeel_ng
    from lstdmu.irl.learner import bookkeeping, shows_progress

    assert shows_progress(None, bookkeeping(lambda record: None))
    assert not shows_progress(None, lambda record: None)
    assert not shows_progress(False, bookkeeping(lambda record: None))
    asked: list[bool] = []

    def recorded(verbose, callback=None):
        asked.append(shows_progress(verbose, callback))
        return asked[-1]

    monkeypatch.setattr(abbeel_ng, "shows_progress", recorded)
    learner = LEARNERS["projection"](problem)
    assert learner.verbose is None
    fit(learner, problem, checkpoint_dir=tmp_path / "a")
    fit(learner, problem)
    fit(learner, problem, checkpoint_dir=tmp_path / "b", on_step=lambda step: None)
    fit(learner, problem, on_step=lambda step: None)
    fit(learner.set_params(verbose=False), problem, checkpoint_dir=tmp_path / "c")
    assert asked == [True, True, False, False, False]


def test_the_digest_hashes_the_flat_description(problem, monkeypatch):
    """Descriptions in the ``{"type", "params"}`` form hash as the flat ones did (the
    registry's ``flat_form``; a stand-in where the registry has none yet)."""
    from lstdmu import registry

    def own_flat_form(desc):
        if isinstance(desc, dict) and set(desc) == {"type", "params"}:
            return {
                "type": desc["type"],
                **{k: own_flat_form(v) for k, v in desc["params"].items()},
            }
        return desc

    def nested(d):
        if isinstance(d, dict) and "type" in d:
            return {
                "type": d["type"],
                "params": {k: nested(v) for k, v in d.items() if k != "type"},
            }
        return d

    flat_form = getattr(registry, "flat_form", None) or own_flat_form
    monkeypatch.setattr(registry, "flat_form", flat_form, raising=False)
    flat = flat_form(problem.psi_sa.describe())
    assert nested(flat) != flat
    settings = {"algorithm": "abbeel-ng", "gamma": 0.9}
    cls = type(problem.psi_sa)
    monkeypatch.setattr(cls, "describe", lambda self: flat)
    before = settings_digest(problem.expert, problem.data, problem.psi_sa, settings)
    monkeypatch.setattr(cls, "describe", lambda self: nested(flat))
    assert settings_digest(problem.expert, problem.data, problem.psi_sa, settings) == before
    settings["gamma"] = 0.95
    assert settings_digest(problem.expert, problem.data, problem.psi_sa, settings) != before


def _cli(*args):
    from lstdmu.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_a_checkpoint_written_by_main_resumes(tmp_path):
    """tests/data/learn-checkpoint-v2: two iterations saved by ``lstdmu learn`` before the
    library owned resuming; run on with --max-iter 4, they are replayed, and the result
    is that of a fresh run."""
    src = DATA / "learn-checkpoint-v2"
    shutil.copytree(src / "run", tmp_path / "run")
    args = [src / "expert.npz", "--other", src / "random.npz", "--env", "lstdmu/GridWorld-v0",
            "--max-iter", 4, "--eps", 0, "--no-progress",
            "--method", "projection"]  # fmt: skip  # its default then; max_margin's now
    res = _cli("learn", *args, "--out", tmp_path / "run")
    assert res.exit_code == 0, res.output
    assert "resuming: 2 iterations done" in res.output
    saved = json.loads((src / "run" / "checkpoint.json").read_text())["iterations"]
    now = json.loads((tmp_path / "run" / "checkpoint.json").read_text())["iterations"]
    assert now[:3] == saved and len(now) == 5  # the saved ones kept, two more
    fresh = _cli("learn", *args, "--out", tmp_path / "fresh")
    assert fresh.exit_code == 0, fresh.output
    assert "resuming" not in fresh.output
    # the saved policy files keep main's file format: compared as policies, the rest as is
    assert_same_folders(tmp_path / "run", tmp_path / "fresh", skip=("policies", "checkpoint"))
    records = [
        json.loads((tmp_path / run / "checkpoint.json").read_text())["iterations"]
        for run in ("run", "fresh")
    ]
    for x, y in zip(*records, strict=True):
        assert {**x, "policy_sha256": None} == {**y, "policy_sha256": None}
        assert_same_actions(
            load_policy(tmp_path / "run" / "policies" / x["policy_file"]),
            load_policy(tmp_path / "fresh" / "policies" / y["policy_file"]),
        )


def test_a_solver_seed_names_the_run_and_a_generator_cannot(problem, tmp_path):
    def seeded(rng):
        return BatchProblem(expert=problem.expert, data=problem.data, phi=problem.phi,
                            psi_sa=problem.psi_sa, gamma=0.9, solver="kernel",
                            solver_options={"rng": rng})  # fmt: skip

    def learner(p):
        return ApprenticeshipLearner.from_problem(p, max_iter=1, eps=0.0)

    fit(learner(seeded(0)), seeded(0), tmp_path / "r")
    with pytest.raises(CheckpointError, match="other data or settings"):
        fit(learner(seeded(1)), seeded(1), tmp_path / "r")
    gen = seeded(np.random.default_rng(0))
    with pytest.raises(lstdmu.DataError, match="a seed, not a Generator"):
        fit(learner(gen), gen, tmp_path / "new" / "r")
    assert not (tmp_path / "new").exists()
