"""Policies named on the command line: ``random``, a saved policy file or ``module:function``.

``module:function`` is the only way lstdmu imports a user's code for a policy, and only
from the command line (``collect --policy``, ``evaluate``): a policy file is decoded into
lstdmu's own policy types and never names a module. The attribute is used as follows:

- a class, or a callable that takes no argument, is a *factory*: it is called once and
  what it returns is the policy (an object with ``__call__`` or ``sample(obs, rng)``);
- anything else callable is the policy itself: ``obs -> action`` for one observation,
  or a batch ``(n, *shape) -> (n,)`` (:class:`lstdmu.policies.Actor` tells which).

The module is imported as Python would from the current folder (which is put first on
``sys.path`` for the import, as ``python -m`` does) or from the environment.
"""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path
from typing import Any

from ..errors import DataError

__all__ = ["ENTRY_POINT", "import_policy", "is_entry_point"]

ENTRY_POINT = re.compile(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*")


def is_entry_point(spec: str) -> bool:
    """``module:function`` (dotted names), and not the name of an existing file."""
    return bool(ENTRY_POINT.fullmatch(spec)) and not Path(spec).exists()


def import_policy(spec: str) -> Any:
    """The policy named by ``module:function`` (see the module's documentation).

    Raises :class:`DataError` (one line) when the module cannot be imported, has no such
    attribute, or the attribute is neither a policy nor a factory of one.
    """
    from ..features.spec import takes_no_argument

    module_name, _, attr = spec.partition(":")
    cwd = str(Path.cwd())
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as exc:  # ImportError, or any error raised while importing it
        raise DataError(
            f"{spec}: expected module:function, could not import the module {module_name!r} "
            f"({type(exc).__name__}: {exc})"
        ) from None
    finally:
        if added:
            sys.path.remove(cwd)
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise DataError(f"{spec}: expected module:function, module {module_name!r} has no "
                            f"{attr!r}")  # fmt: skip
        obj = getattr(obj, part)
    if not callable(obj):
        raise DataError(
            f"{spec}: expected a policy (a callable obs -> action) or a factory of one, got "
            f"{type(obj).__name__}"
        )
    if isinstance(obj, type) or takes_no_argument(obj):
        try:
            made = obj()
        except Exception as exc:
            raise DataError(f"{spec}: the factory raised {type(exc).__name__}: {exc}") from None
        if not (callable(made) or callable(getattr(made, "sample", None))):
            raise DataError(
                f"{spec}: expected the factory to return a policy (a callable obs -> action, "
                f"or an object with sample(obs, rng)), got {type(made).__name__}"
            )
        return made
    return obj
