"""The registry: names resolve to what registered them, unknown names are refused by name,
and descriptions of both the new and the old form read back."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lstdmu import registry
from lstdmu.errors import DataError


def test_register_get_name_of_round_trip():
    @registry.register("feature", "TestOnlyMap")
    class Map:
        pass

    assert registry.get("feature", "TestOnlyMap") is Map
    assert registry.name_of("feature", Map()) == "TestOnlyMap"
    assert "TestOnlyMap" in registry.names("feature")
    assert registry.describe("feature", Map(), {"k": 1}) == {
        "type": "TestOnlyMap",
        "params": {"k": 1},
    }


def test_a_taken_name_is_refused_unless_replaced():
    @registry.register("policy", "TestOnlyPolicy")
    class A:
        pass

    class B:
        pass

    with pytest.raises(DataError, match="already"):
        registry.register("policy", "TestOnlyPolicy")(B)
    registry.register("policy", "TestOnlyPolicy", replace=True)(B)
    assert registry.get("policy", "TestOnlyPolicy") is B
    assert registry.name_of("policy", B()) == "TestOnlyPolicy"
    with pytest.raises(DataError):
        registry.name_of("policy", A())


def test_unknown_kind_and_name_are_named():
    with pytest.raises(DataError, match="expected a kind in"):
        registry.names("colour")
    with pytest.raises(DataError, match=r"expected a solver type in .*got 'nope'"):
        registry.get("solver", "nope")
    with pytest.raises(DataError, match="register it with"):
        registry.name_of("reward", object())


@given(
    name=st.text(min_size=1, max_size=8),
    params=st.dictionaries(st.text(max_size=5).filter(lambda k: k != "type"), st.integers()),
)
def test_both_description_forms_read_back(name, params):
    assert registry.params_of({"type": name, "params": params}, "x") == (name, params)
    if "params" not in params:
        assert registry.params_of({"type": name, **params}, "x") == (name, params)


@pytest.mark.parametrize(
    "desc",
    [
        None,
        [],
        {"params": {}},
        {"type": 3},
        {"type": "A", "params": []},
        {"type": "A", "params": {}, "x": 1},
    ],
)
def test_malformed_descriptions_are_refused(desc):
    with pytest.raises(DataError, match="where"):
        registry.params_of(desc, "where")
