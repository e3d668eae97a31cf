"""Every option's help reaches ``--help`` whole: rich reads ``[...]`` as markup and drops
it (``[default: 0.9]`` printed as nothing), so a help text with brackets loses words."""

from __future__ import annotations

import re

import click
import pytest
import typer
from typer.testing import CliRunner

from lstdmu.cli import app

runner = CliRunner()


def _commands() -> list[tuple[str, click.Command]]:
    group = typer.main.get_command(app)
    return sorted(group.commands.items())


def _words(text: str) -> str:
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


@pytest.mark.parametrize("name, command", _commands(), ids=[n for n, _ in _commands()])
def test_every_option_help_is_printed_whole(name, command):
    result = runner.invoke(app, [name, "--help"], env={"COLUMNS": "2000", "TERMINAL_WIDTH": "2000"})
    assert result.exit_code == 0, result.output
    shown = _words(result.output)
    for param in command.params:
        text = getattr(param, "help", None)
        if text:
            assert _words(text) in shown, (name, param.name, text)
