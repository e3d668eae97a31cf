"""The ``lstdmu`` command line (typer); each sub-module adds its commands to ``app``."""

from __future__ import annotations

from typing import Annotated

import typer

app = typer.Typer(
    name="lstdmu",
    help="Batch, off-policy, model-free apprenticeship learning (LSTD-mu + LSPI).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def main() -> None:
    """Console entry point.

    The last line of defence of the error convention: an lstdmu error (raised on purpose,
    it names what was expected) or an OSError (the system refused a file) that a command
    did not report is one ``error:`` line and exit code 2. Anything else is a bug and
    keeps its traceback.
    """
    from ..errors import LstdmuError
    from ._common import summarise_warnings

    try:
        app()
    except (LstdmuError, OSError) as exc:
        from ._common import fail

        try:
            fail(exc)
        except typer.Exit as done:
            raise SystemExit(done.exit_code) from None
    finally:
        summarise_warnings()


def _print_version(value: bool) -> None:
    if value:
        import lstdmu

        typer.echo(f"lstdmu {lstdmu.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", help="Print the version and exit.", callback=_print_version, is_eager=True
        ),
    ] = False,
) -> None:
    """Batch, off-policy, model-free apprenticeship learning (LSTD-mu + LSPI)."""
    from ._common import print_warnings

    print_warnings()


from . import data as _data  # noqa: E402,F401  (registers collect, info, convert)
from . import evaluate as _evaluate  # noqa: E402,F401  (registers evaluate)
from . import experiments as _experiments  # noqa: E402,F401  (registers reproduce, report)
from . import learn as _learn  # noqa: E402,F401  (registers learn)
from . import show as _show  # noqa: E402,F401  (registers show)
from . import solve as _solve  # noqa: E402,F401  (registers solve)
