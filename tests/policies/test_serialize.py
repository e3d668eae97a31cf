"""Saved rewards and policies: JSON + .npz, never pickled, loaded ones act identically."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import lstdmu
from lstdmu import DataError, LinearReward
from lstdmu.experiments import pendulum_features
from lstdmu.features import RBF, Fourier, StateAction, Tabular, from_description, grid
from lstdmu.irl import MixturePolicy
from lstdmu.policies import ConstantPolicy, GreedyPolicy, TabularPolicy, UniformPolicy
from lstdmu.policies.serialize import load_policy, load_reward, save_policy, save_reward

RNG = np.random.default_rng(0)
BOX = RNG.uniform(-1.5, 1.5, size=(300, 2))


def bases():
    return {
        "rbf": pendulum_features()[0],
        "rbf_bounds": RBF.from_bounds([-1, -2], [1, 2], [4, 3], bias=False),
        "fourier": Fourier([-1.5, -1.5], [1.5, 1.5], 3),
    }


@pytest.mark.parametrize("name", ["rbf", "rbf_bounds", "fourier"])
def test_greedy_policy_acts_identically(tmp_path, name):
    psi = StateAction(bases()[name], 3)
    policy = GreedyPolicy(RNG.normal(size=psi.n_features), psi)
    json_path = save_policy(policy, tmp_path / "pol")
    assert json_path == tmp_path / "pol.json"
    (npz,) = tmp_path.glob("pol.*.npz")
    assert npz.name == f"pol.{json.loads(json_path.read_text())['sha256'][:16]}.npz"
    loaded = load_policy(tmp_path / "pol")
    np.testing.assert_array_equal(loaded(BOX), policy(BOX))
    np.testing.assert_array_equal(loaded.q_values(BOX), policy.q_values(BOX))
    np.testing.assert_array_equal(loaded.weights, policy.weights)


def test_lspi_policy_round_trip_on_the_pendulum(tmp_path):
    data = lstdmu.collect("lstdmu/InvertedPendulum-v0", "random", n_episodes=30, seed=1)
    psi = StateAction(bases()["rbf"], 3)
    reward = lambda s: -(np.abs(s[:, 0]) > np.pi / 2).astype(float)  # noqa: E731
    policy = lstdmu.lspi(data, reward, psi, gamma=0.9, max_iter=5).policy
    loaded = load_policy(save_policy(policy, tmp_path / "lspi.json"))
    np.testing.assert_array_equal(loaded(data.observations), policy(data.observations))
    assert len(np.unique(policy(data.observations))) > 1  # a non-trivial policy


def test_tabular_constant_uniform_policies(tmp_path):
    states = np.arange(25)
    table = TabularPolicy(RNG.integers(0, 4, 25), n_actions=4)
    t2 = load_policy(save_policy(table, tmp_path / "table"))
    np.testing.assert_array_equal(t2(states), table(states))
    assert t2.n_actions == 4
    const = load_policy(save_policy(ConstantPolicy(2, n_actions=3), tmp_path / "const"))
    assert isinstance(const, ConstantPolicy) and const.action == 2 and const.n_actions == 3
    uni = load_policy(save_policy(UniformPolicy(5), tmp_path / "uni"))
    a = uni.sample(BOX, np.random.default_rng(3))
    b = UniformPolicy(5).sample(BOX, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


def test_mixture_policy(tmp_path):
    psi = StateAction(Tabular(25), 4)
    greedy = GreedyPolicy(RNG.normal(size=100), psi)
    mix = MixturePolicy(
        [ConstantPolicy(0, 4), greedy, TabularPolicy(np.arange(25) % 4, 4)],
        np.array([0.25, 0.5, 0.25]),
    )
    loaded = load_policy(save_policy(mix, tmp_path / "mix"))
    np.testing.assert_array_equal(loaded.weights, mix.weights)
    states = np.arange(25)
    for got, want in zip(loaded.components, mix.components, strict=True):
        assert type(got) is type(want)
        np.testing.assert_array_equal(got(states), want(states))
    np.testing.assert_array_equal(
        loaded.draw(50, np.random.default_rng(1)), mix.draw(50, np.random.default_rng(1))
    )


@pytest.mark.parametrize("phi", [Tabular(25), *bases().values()], ids=lambda p: repr(p)[:10])
def test_reward_round_trip(tmp_path, phi):
    theta = RNG.normal(size=phi.n_features)
    reward = LinearReward(theta / np.linalg.norm(theta), phi)
    loaded = load_reward(save_reward(reward, tmp_path / "reward"))
    x = np.arange(25) if isinstance(phi, Tabular) else BOX
    np.testing.assert_array_equal(loaded(x), reward(x))
    np.testing.assert_array_equal(loaded.theta, reward.theta)
    assert loaded.phi.describe() == phi.describe()


def test_files_are_json_and_plain_arrays(tmp_path):
    psi = StateAction(Fourier([0, 0], [1, 1], 2), 2)
    save_policy(GreedyPolicy(RNG.normal(size=psi.n_features), psi), tmp_path / "p")
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["format"] == "lstdmu.policy" and doc["policy"]["type"] == "GreedyPolicy"
    assert doc["version"] == 3
    assert doc["policy"]["params"]["psi_sa"]["params"]["base"] == {
        "type": "Fourier",
        "params": {"low": [0.0, 0.0], "high": [1.0, 1.0], "order": 2},
    }
    with np.load(tmp_path / doc["arrays"], allow_pickle=False) as npz:  # would raise on objects
        assert npz["weights"].dtype == np.float64


def test_refusals(tmp_path):
    with pytest.raises(DataError, match="save_policy: .*registered policy type.*got function"):
        save_policy(lambda obs: np.zeros(len(obs), int), tmp_path / "f")
    with pytest.raises(DataError, match="cannot be described"):
        save_reward(LinearReward(np.ones(2), lambda s: np.ones((len(s), 2))), tmp_path / "r")
    save_reward(LinearReward(np.ones(25), Tabular(25)), tmp_path / "r")
    with pytest.raises(DataError, match="expected format 'lstdmu.policy', got 'lstdmu.reward'"):
        load_policy(tmp_path / "r")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DataError, match="bad.json: expected a JSON document"):
        load_policy(tmp_path / "bad.json")


def test_a_pair_that_does_not_belong_together_is_refused(tmp_path):
    a = json.loads(save_policy(TabularPolicy(np.zeros(5, int), 2), tmp_path / "a").read_text())
    b = json.loads(save_policy(TabularPolicy(np.ones(5, int), 2), tmp_path / "b").read_text())
    (tmp_path / a["arrays"]).write_bytes((tmp_path / b["arrays"]).read_bytes())
    with pytest.raises(DataError, match="SHA-256"):
        load_policy(tmp_path / "a")


def test_saving_again_replaces_the_pair(tmp_path):
    save_policy(TabularPolicy(np.zeros(5, int), 2), tmp_path / "p")
    save_policy(TabularPolicy(np.ones(5, int), 2), tmp_path / "p")
    assert len(list(tmp_path.glob("p.*.npz"))) == 1  # the old arrays are removed
    np.testing.assert_array_equal(load_policy(tmp_path / "p")(np.arange(5)), np.ones(5))


@pytest.mark.parametrize("stage", ["arrays", "json"])
def test_interrupted_save_keeps_the_old_pair(tmp_path, monkeypatch, stage):
    save_policy(TabularPolicy(np.zeros(5, int), 2), tmp_path / "p")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def failing(self, *args, **kwargs):
        raise OSError("disk full")

    # The arrays are written with write_bytes, then the JSON with write_text.
    monkeypatch.setattr(Path, "write_bytes" if stage == "arrays" else "write_text", failing)
    with pytest.raises(OSError):
        save_policy(TabularPolicy(np.ones(5, int), 2), tmp_path / "p")
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no temp file left
    np.testing.assert_array_equal(load_policy(tmp_path / "p")(np.arange(5)), np.zeros(5))


# ------------------------------------------------ the description is covered too
def _rewrite(json_path: Path, change) -> None:
    """Change the document, then give it a digest that matches (a consistent forgery)."""
    from lstdmu.policies.serialize import _DIGEST, _canonical

    doc = json.loads(json_path.read_text())
    change(doc)
    doc[_DIGEST] = hashlib.sha256(_canonical(doc)).hexdigest()
    json_path.write_text(json.dumps(doc))


def _pendulum_policy(tmp_path: Path) -> Path:
    psi = StateAction(bases()["rbf"], 3)
    return save_policy(GreedyPolicy(RNG.normal(size=psi.n_features), psi), tmp_path / "pol")


def _psi(doc):
    return doc["policy"]["params"]["psi_sa"]["params"]


def _base(doc):
    return _psi(doc)["base"]["params"]


@pytest.mark.parametrize(
    "edit",
    [
        lambda d: _base(d)["sigma"].__setitem__(0, 2.0),
        lambda d: _base(d)["centers"][0].__setitem__(0, 0.5),
        lambda d: _psi(d).__setitem__("n_actions", 2),
        lambda d: d["policy"]["params"]["weights"].__setitem__("array", "other"),
        lambda d: d.__setitem__("arrays", "pol.0000000000000000.npz"),
        lambda d: d.__setitem__("sha256", "0" * 64),
        lambda d: d.pop("description_sha256"),
    ],
    ids=["sigma", "centre", "n_actions", "array key", "arrays file", "sha256", "no digest"],
)
def test_a_changed_description_is_refused(tmp_path, edit):
    json_path = _pendulum_policy(tmp_path)
    doc = json.loads(json_path.read_text())
    edit(doc)
    json_path.write_text(json.dumps(doc, indent=2))
    with pytest.raises(DataError, match="description_sha256"):
        load_policy(json_path)


def test_a_changed_reward_description_is_refused(tmp_path):
    json_path = save_reward(LinearReward(np.ones(10), bases()["rbf"]), tmp_path / "r")
    text = json_path.read_text().replace('"bias": true', '"bias": false')
    json_path.write_text(text)
    with pytest.raises(DataError, match="description_sha256"):
        load_reward(json_path)


def test_version_1_files_still_load(tmp_path):
    json_path = _pendulum_policy(tmp_path)
    want = load_policy(json_path)
    doc = json.loads(json_path.read_text())
    del doc["description_sha256"]
    doc["version"] = 1
    json_path.write_text(json.dumps(doc))
    np.testing.assert_array_equal(load_policy(json_path).weights, want.weights)


def test_sizes_are_checked_before_a_basis_is_built(tmp_path, monkeypatch):
    import lstdmu.features.maps

    json_path = _pendulum_policy(tmp_path)  # 10 features x 3 actions = 30 weights
    _rewrite(json_path, lambda d: _psi(d).__setitem__("n_actions", 4))

    def never(*args):
        raise AssertionError("a basis was built before the sizes were checked")

    monkeypatch.setattr(lstdmu.features.maps, "from_description", never)
    with pytest.raises(DataError, match=r"weights: expected shape \(40,\).*got \(30,\)"):
        load_policy(json_path)
    r = save_reward(LinearReward(np.ones(25), Tabular(25)), tmp_path / "r")
    _rewrite(r, lambda d: d["reward"]["params"]["phi"]["params"].__setitem__("n_states", 24))
    with pytest.raises(DataError, match=r"theta: expected shape \(24,\)"):
        load_reward(r)
    mix = save_policy(
        MixturePolicy([ConstantPolicy(0, 2), ConstantPolicy(1, 2)], np.array([0.5, 0.5])),
        tmp_path / "mix",
    )
    parts = lambda d: d["policy"]["params"]["components"]  # noqa: E731
    _rewrite(mix, lambda d: parts(d).append(parts(d)[0]))
    with pytest.raises(DataError, match="one per component"):
        load_policy(mix)


def test_a_description_over_the_caps_is_refused_by_name_before_allocating(tmp_path):
    # Fourier(d=12, order=9): 10^12 coefficients, which would exhaust memory
    r = save_reward(LinearReward(np.ones(16), Fourier([0, 0], [1, 1], 3)), tmp_path / "r")

    def huge(d):
        d["reward"]["params"]["phi"]["params"].update(low=[0.0] * 12, high=[1.0] * 12, order=9)

    _rewrite(r, huge)
    with pytest.raises(DataError, match=r"MAX_FOURIER_FEATURES = 1048576 .* = 1000000000000"):
        load_reward(r)
    with pytest.raises(DataError, match="MAX_FOURIER_FEATURES"):
        Fourier(np.zeros(12), np.ones(12), 9)
    with pytest.raises(DataError, match="MAX_FOURIER_FEATURES"):
        from_description({"type": "Fourier", "low": [0] * 12, "high": [1] * 12, "order": 9})


def test_rbf_centres_over_the_cap_are_refused(tmp_path, monkeypatch):
    import lstdmu.features.maps as features

    path = save_reward(LinearReward(np.ones(10), bases()["rbf"]), tmp_path / "r")  # 9 centres
    monkeypatch.setattr(features, "MAX_RBF_CENTERS", 8)
    with pytest.raises(DataError, match="MAX_RBF_CENTERS = 8 centres, got 9"):
        load_reward(path)
    with pytest.raises(DataError, match="MAX_RBF_CENTERS"):
        RBF(np.zeros((9, 2)))
    with pytest.raises(DataError, match="MAX_RBF_CENTERS"):
        from_description({"type": "RBF", "centers": [[0.0]] * 9, "sigma": [1.0], "bias": True})


def test_non_finite_numbers_in_the_json_are_refused(tmp_path):
    json_path = _pendulum_policy(tmp_path)
    text = json_path.read_text().replace('"sigma": [\n', '"sigma": [\n NaN, ', 1)
    json_path.write_text(text)
    with pytest.raises(DataError, match="finite|description_sha256"):
        load_policy(json_path)


def test_stochastic_tabular_policies_scaled_features_and_state_action_rewards_round_trip(
    tmp_path,
):
    from lstdmu.features import RBF, ScaledFeatures, StateAction
    from lstdmu.policies import TabularStochasticPolicy
    from lstdmu.policies.rewards import LinearReward, LinearStateActionReward
    from lstdmu.policies.serialize import load_policy, load_reward, save_policy, save_reward

    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.ones(3), size=7)
    back = load_policy(save_policy(TabularStochasticPolicy(probs), tmp_path / "p"))
    np.testing.assert_array_equal(back.probabilities(np.arange(7)), probs)
    rbf = RBF(grid([0.0, 1.0], [0.0, 1.0]), 0.5)
    scaled = ScaledFeatures(rbf, np.zeros(5), np.full(5, 2.0))
    obs = rng.uniform(0, 1, (6, 2))
    r = load_reward(save_reward(LinearReward(rng.normal(size=5), scaled), tmp_path / "r"))
    assert isinstance(r.phi, ScaledFeatures)
    np.testing.assert_array_equal(r.phi(obs), scaled(obs))
    sa = StateAction(rbf, 2)
    theta = rng.normal(size=10)
    back_sa = load_reward(save_reward(LinearStateActionReward(theta, sa), tmp_path / "rsa"))
    acts = rng.integers(2, size=6)
    np.testing.assert_allclose(back_sa(obs, acts), sa(obs, acts) @ theta, rtol=1e-14)
    each = [sa(obs, np.full(6, a)) @ theta for a in range(2)]
    np.testing.assert_allclose(back_sa.all_actions(obs), np.c_[each[0], each[1]], rtol=1e-14)


def test_kernel_state_action_reward_equals_a_plain_loop_and_round_trips(tmp_path):
    """R(s, a) = sum_i c_i exp(-g ||psi(s, a) - x_i||^2) + b, saved and loaded bit for bit."""
    from lstdmu.policies.rewards import KernelStateActionReward

    rng = np.random.default_rng(1)
    sa = StateAction(RBF(grid([0.0, 1.0], [0.0, 1.0]), 0.5), 3)
    support = sa(rng.uniform(0, 1, (9, 2)), rng.integers(3, size=9))
    coef, b, g = rng.normal(size=9), 0.3, 2.5
    reward = KernelStateActionReward(support, coef, b, g, sa, gamma=0.9)
    obs, acts = rng.uniform(0, 1, (6, 2)), rng.integers(3, size=6)
    z = sa(obs, acts)
    pairs = list(zip(support, coef, strict=True))
    want = [sum(c * np.exp(-g * np.sum((z[j] - x) ** 2)) for x, c in pairs) + b for j in range(6)]
    np.testing.assert_allclose(reward(obs, acts), want, rtol=1e-12)
    each = [reward(obs, np.full(6, a)) for a in range(3)]
    np.testing.assert_array_equal(reward.all_actions(obs), np.column_stack(each))
    back = load_reward(save_reward(reward, tmp_path / "k"))
    assert isinstance(back, KernelStateActionReward) and back.gamma == 0.9
    np.testing.assert_array_equal(back(obs, acts), reward(obs, acts))
    for bad, words in [
        ({"kernel_gamma": 0.0}, "kernel_gamma: expected a positive number"),
        ({"coef": coef[:3]}, "expected support"),
        ({"support": support[:, :5]}, "expected support"),
        ({"intercept": np.nan}, "expected finite"),
    ]:
        args = {"support": support, "coef": coef, "intercept": b, "kernel_gamma": g, **bad}
        with pytest.raises(DataError, match=words):
            KernelStateActionReward(**args, psi_sa=sa)


# ------------------------------------------- files written before the registry
V1 = Path(__file__).resolve().parents[1] / "data" / "v1"


def _described(obj, kind):
    """An object's description and arrays, as save_policy / save_reward write them."""
    from lstdmu.policies._data import encode

    arrays: dict = {}
    return encode(kind, obj, arrays, ""), arrays


def _v1_cases():
    from tests.data.v1 import objects

    return [(n, "policy", o) for n, o in objects.policies().items()] + [
        (n, "reward", o) for n, o in objects.rewards().items()
    ]


@pytest.mark.parametrize(
    "name, kind, fresh", _v1_cases(), ids=lambda c: c if isinstance(c, str) else ""
)
def test_files_of_format_2_load_as_the_objects_they_were_written_from(name, kind, fresh):
    from tests.data.v1 import objects

    doc = json.loads((V1 / f"{name}.json").read_text())
    assert doc["version"] == 2 and "params" not in doc[kind]  # the flat form of main then
    loaded = (load_policy if kind == "policy" else load_reward)(V1 / name)
    assert type(loaded) is type(fresh)
    (got, got_arrays), (want, want_arrays) = _described(loaded, kind), _described(fresh, kind)
    assert got == want
    assert got_arrays.keys() == want_arrays.keys()
    for key in got_arrays:
        np.testing.assert_array_equal(got_arrays[key], want_arrays[key])
    expected = np.asarray(json.loads((V1 / "expected.json").read_text())[name])
    got_probe = objects.probe(loaded)
    if np.issubdtype(np.asarray(got_probe).dtype, np.floating):
        # expected.json was computed on another machine: BLAS may differ in the last bits
        np.testing.assert_allclose(got_probe, expected, rtol=1e-12, atol=1e-15)
    else:  # actions
        np.testing.assert_array_equal(got_probe, expected)


def test_a_learn_folder_and_a_saved_learner_of_format_2_load():
    from lstdmu.features import RBF, StateAction, Tabular
    from lstdmu.irl.bc import BehaviourCloning
    from lstdmu.policies.cloned import ClonedPolicy
    from tests.data.v1.objects import PROBE_BOX

    expected = json.loads((V1 / "learn_expected.json").read_text())
    policy = load_policy(V1 / "learn" / "policy.json")
    assert isinstance(policy, GreedyPolicy)
    assert policy.psi_sa.describe() == StateAction(Tabular(25), 4).describe()
    np.testing.assert_array_equal(policy(np.arange(25)), expected["learn/policy"])
    reward = load_reward(V1 / "learn" / "reward.json")
    assert reward.phi.describe() == Tabular(25).describe() and reward.gamma == 0.9
    np.testing.assert_array_equal(reward(np.arange(25)), expected["learn/reward"])
    mixture = load_policy(V1 / "learn" / "mixture.json")
    draws = mixture.draw(20, np.random.default_rng(5))
    np.testing.assert_array_equal(draws, expected["learn/mixture"])
    clone = load_policy(V1 / "learn_bc" / "policy.json")
    assert isinstance(clone, ClonedPolicy) and isinstance(clone.features, RBF)
    np.testing.assert_array_equal(clone(PROBE_BOX), expected["learn_bc/policy"])
    learner = BehaviourCloning.load(V1 / "learner_bc")
    want = RBF.from_bounds([-1, -1], [1, 1], 2)
    assert learner.features.describe() == want.describe() and learner.Cs == (1.0,)
    np.testing.assert_array_equal(
        learner.policy_(PROBE_BOX),
        clone.__class__(learner.policy_.model, want, learner.policy_.classes, 3)(PROBE_BOX),
    )


def test_every_file_of_tests_data_v1_is_one_of_the_checked():
    """A file added to tests/data/v1 is checked by the tests above or this fails."""
    checked = {name for name, _, _ in _v1_cases()} | {"expected", "learn_expected"}
    assert {p.stem for p in V1.glob("*.json")} == checked
    folders = {p.parent.name for p in V1.rglob("*.json") if p.parent != V1}
    assert folders == {"learn", "learn_bc", "learner_bc"}
    assert {p.name for p in (V1 / "learn").glob("*.json")} == {
        "mixture.json",
        "policy.json",
        "reward.json",
    }
