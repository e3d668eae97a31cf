"""A small run of the fuzz benchmark (``python -m benchmarks.fuzz_io`` runs 3,000 files)."""

from __future__ import annotations

import pytest

from benchmarks import bombs, fuzz_io


@pytest.mark.slow
def test_a_hundred_mutated_files_and_the_bombs():
    result = fuzz_io.run(100, seed=0, timeout=60)
    print("\n".join(result["examples"] + fuzz_io.report(result, 100, 0)))
    counts = result["counts"]
    assert sum(sum(c.values()) for c in counts.values()) >= 100
    for kind, c in counts.items():
        assert c["crash"] == 0 and c["hang"] == 0, (kind, c)
        assert c["altered"] == 0, (kind, c)  # every format is checksummed
    assert [outcome for _, outcome, _ in result["bombs"]] == ["refused"] * len(bombs.BUILDERS)
    assert result["peak_mb"] <= result["bound_mb"]
    assert fuzz_io.failures(result) == 0
