"""Shared pieces of the command line: the click group, user errors, option parsing."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["UserError", "app", "option_value", "path_option", "resolve_controller"]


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




def resolve_controller(name: str, *, file_ctrl=None, start=None, tuned: bool = False, gains: str | None = None,
                       source: str = "--params"):
    """The controller ``name``: gains from a parameter file's [controller] (``file_ctrl``) or
    ``start`` (e.g. a run.json's), replaced by the shipped tuned gains (``--tuned``) and
    updated by ``--gains``. Errors are one-line ``UserError``s naming the option."""
    from ehservo.control import CONTROLLERS, make_controller, parse_gains

    if name not in CONTROLLERS:
        raise UserError(f"--controller: unknown controller {name!r}; known: {', '.join(sorted(CONTROLLERS))}")
    if file_ctrl is not None and file_ctrl.name != name:
        raise UserError(f"--params: {source} holds gains for {file_ctrl.name!r}, not {name!r}")
    start = file_ctrl or start
    merged = dict(start.gains()) if start is not None else {}
    if tuned:
        from ehservo.study.scenarios import load_tuned

        if file_ctrl is not None:
            raise UserError(f"--tuned: {source} already holds gains for {file_ctrl.name!r}; give one or the other")
        shipped = load_tuned()
        if name not in shipped:
            raise UserError(
                f"--tuned: no shipped tuned gains for {name!r}; shipped: {', '.join(sorted(shipped)) or 'none'}"
            )
        merged = dict(shipped[name].gains)
    if gains:
        merged.update(option_value(parse_gains, "--gains", gains))
    return make_controller(name, merged)
