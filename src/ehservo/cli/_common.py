"""Shared pieces of the command line: the click group, user errors, option parsing."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["UserError", "app", "option_value", "path_option"]


class UserError(Exception):
    """An error in what the user asked for (reported in one line, exit 2)."""


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ehservo")
def app() -> None:
    """ehservo: design, tune and verify position controllers (SMC, DSVSC, PID) for
    electro-hydraulic valve-controlled cylinders."""


#: a file argument
path_option = click.Path(path_type=Path, dir_okay=False)


def option_value(parse, option: str, text: str):
    """Parse an option value, naming the option in the error."""
    try:
        return parse(text)
    except ValueError as exc:
        raise UserError(f"{option}: {exc}") from None


