"""``python -m lstdmu.cli``: the same as the ``lstdmu`` command."""

from . import main

main()
