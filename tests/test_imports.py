"""Import on use: ``import lstdmu`` and the command line load none of the heavy packages
(their time is in ``benchmarks/imports.py``; nothing here is timed)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("cvxpy", "matplotlib", "pyarrow", "scipy.stats", "dask", "minari", "sklearn")


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.mark.parametrize("module", ["lstdmu", "lstdmu.cli"])
def test_importing_loads_no_heavy_package(module):
    code = f"import sys, {module}\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    assert _run(code).split() == []


def test_import_lstdmu_loads_no_numpy_or_gymnasium():
    code = "import sys, lstdmu\n"
    code += "print([m for m in ('numpy', 'gymnasium', 'scipy') if m in sys.modules])"
    assert _run(code).strip() == "[]"


@pytest.mark.parametrize(
    "code",
    [
        "import lstdmu\nimport gymnasium as gym",  # registered as gymnasium loads
        "import gymnasium as gym\nimport lstdmu",  # registered at once
        "import lstdmu.envs\nimport gymnasium as gym",  # lstdmu.envs loads gymnasium itself
        "import lstdmu.irl\nimport gymnasium as gym",
    ],
)
def test_environments_are_registered_in_any_import_order(code):
    code += "\nfrom lstdmu.envs import GRIDWORLD_ID, MOUNTAINCAR_ID, PENDULUM_ID\n"
    code += "for i in (GRIDWORLD_ID, MOUNTAINCAR_ID, PENDULUM_ID): gym.make(i).close()\nprint('ok')"
    assert _run(code).strip() == "ok"


def test_every_public_name_resolves():
    import lstdmu

    for name in lstdmu.__all__:
        assert getattr(lstdmu, name) is not None, name
    assert set(lstdmu.__all__) <= set(dir(lstdmu))
    with pytest.raises(AttributeError, match="no_such_name"):
        lstdmu.no_such_name  # noqa: B018


def test_submodules_resolve_as_attributes():
    """``import lstdmu`` then ``lstdmu.errors.DataError``, as when ``__init__`` imported them."""
    code = "import lstdmu\nprint(lstdmu.errors.DataError.__name__, lstdmu.td.statistics.__name__)"
    assert _run(code).split() == ["DataError", "lstdmu.td.statistics"]


def test_version_is_the_installed_metadata():
    from importlib.metadata import version

    import lstdmu

    assert lstdmu.__version__ == version("lstd-mu")
    out = subprocess.run(
        [sys.executable, "-m", "lstdmu.cli", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"lstdmu {version('lstd-mu')}"


def test_the_command_line_names_the_registered_figures():
    """The CLI lists the figures without importing the experiments: the same names."""
    from lstdmu.cli.experiments import _FIGURES
    from lstdmu.experiments import figures

    assert tuple(_FIGURES) == tuple(figures())
