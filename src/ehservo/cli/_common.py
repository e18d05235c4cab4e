"""Shared pieces of the command line: the click group, user errors, option parsing, progress.

Nothing here imports numpy or numba: options are parsed and checked (names,
units, output folder, run size) before the simulation kernels load, so
``--help`` and every such error answer at once.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import click

__all__ = ["UserError", "app", "option_value", "path_option", "out_option", "check_name", "PLANT_NAMES",
           "CONTROLLER_NAMES", "ESTIMATOR_NAMES", "gains_text", "loop_cache_warm",
           "compiling_notice", "COMPILE_SECONDS", "working", "resolve_controller", "count_range",
           "processes_range"]


class UserError(Exception):
    """An error in what the user asked for (reported in one line, exit 2)."""


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ehservo")
def app() -> None:
    """ehservo: design, tune and verify position controllers (SMC, DSVSC, PID) for
    electro-hydraulic valve-controlled cylinders."""


#: a file argument
path_option = click.Path(path_type=Path, dir_okay=False)
#: an output folder (as typed: '' is refused by ehservo.core.atomic, not turned into '.')
out_option = click.STRING

# Names the registries hold (ehservo.model.registry.PLANTS, ehservo.control.CONTROLLERS,
# ehservo.sim.estimators.ESTIMATORS), kept here so that a misspelt name is refused before
# numba loads; tests/test_cli_hardening.py checks that they agree with the registries.
PLANT_NAMES = ("bench", "linear3", "linear5")
CONTROLLER_NAMES = ("dsvsc", "ismc", "pid", "smc", "stsmc", "tsmc")
ESTIMATOR_NAMES = ("fd", "full", "levant", "observer")


def count_range(name: str, min: int = 1) -> click.IntRange:
    """An integer option from ``min`` to the limit of the count ``name`` (``ehservo.core.budget.COUNT_LIMITS``):
    a larger value is refused with the number and the limit before anything starts."""
    from ehservo.core.budget import COUNT_LIMITS

    return click.IntRange(min=min, max=COUNT_LIMITS[name])


def processes_range(min: int = 1) -> click.IntRange:
    """A count of local worker processes, at most ``ehservo.core.budget.process_limit()`` (4 per CPU)."""
    from ehservo.core.budget import process_limit

    return click.IntRange(min=min, max=process_limit())


def option_value(parse, option: str, text: str):
    """Parse an option value, naming the option in the error."""
    try:
        return parse(text)
    except ValueError as exc:
        raise UserError(f"{option}: {exc}") from None


def resolve_controller(name: str, *, file_ctrl=None, start=None, tuned: bool = False, gains: str | None = None,
                       source: str = "--params", defaults=None):
    """The controller ``name``: gains from a parameter file's [controller] (``file_ctrl``) or
    ``start`` (e.g. a run.json's), else ``defaults`` (e.g. the plant's own defaults,
    ``ehservo.control.defaults``), replaced by the shipped tuned gains (``--tuned``) and
    updated by ``--gains``. Errors are one-line ``UserError``s naming the option."""
    from ehservo.control import make_controller, parse_gains

    if file_ctrl is not None and file_ctrl.name != name:
        raise UserError(f"--params: {source} holds gains for {file_ctrl.name!r}, not {name!r}")
    start = file_ctrl or start
    merged = dict(start.gains()) if start is not None else dict(defaults or {})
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
    return option_value(lambda g: make_controller(name, g), "--gains", merged)


def check_name(option: str, value: str, known: tuple[str, ...], what: str) -> str:
    """``value`` if it is one of ``known``, else a one-line error naming the option."""
    if value not in known:
        raise UserError(f"{option}: unknown {what} {value!r}; known: {', '.join(known)}")
    return value


def gains_text(option: str, text: str) -> str:
    """Refuse empty items in a gains list (``kp=5,,ki=1``); returns ``text``."""
    items = text.split(",")
    if any(not item.strip() for item in items):
        raise UserError(f"{option}: empty item in {text!r}; write 'name=value' items separated by single commas")
    return text


# --------------------------------------------------------------------------- first contact
#: the one-off numba compilation of one loop entry point (a plant family x controller
#: pair, single run or batch), on the 2-core development machine at load about 8
#: (benchmarks/bench_cli_startup.py --cold, after the per-pair loop landed): 3-8 s for
#: linear3/pid, linear and pid entries 3-4 s each, the paper study's bench smc, bench dsvsc
#: and linear3 dsvsc about 19 s each (a cold paper reproduce 73 s against 16 s warm)
COMPILE_SECONDS = 15

def loop_cache_warm(kind: str, family: str, controller: str) -> bool:
    """Whether numba's on-disk cache holds the loop entry ``run_<kind>__<family>__<controller>``.

    Cheap: looks for numba's index file (``_kernels.run_one__linear__pid-*.nbi``) in the
    cache folder of the current kernel sources (``ehservo.core.cache.cache_dir``), without
    importing numba. ``kind`` is ``"one"`` (single runs) or ``"batch"``.
    """
    import hashlib
    import importlib.util

    from ehservo.core.cache import cache_dir

    spec = importlib.util.find_spec("ehservo.sim")
    if spec is None or not spec.submodule_search_locations:  # pragma: no cover
        return False
    # numba's own sub-folder for a source folder: '<name>_<sha1 of its absolute path>'
    # (numba.core.caching._CacheLocator.get_suitable_cache_subpath)
    folder = os.path.abspath(list(spec.submodule_search_locations)[0])
    sub = f"{os.path.basename(folder)}_{hashlib.sha1(folder.encode()).hexdigest()}"
    pattern = f"_kernels.run_{kind}__{family}__{controller}-*.nbi"
    return any(True for _ in (cache_dir() / sub).glob(pattern))


def compiling_notice(entries: list[tuple[str, str, str]]) -> bool:
    """Say on stderr that loop entries compile now, when their cache is cold; returns whether it did.

    ``entries``: ``(kind, family, controller)`` of every entry the command will run.
    ``EHSERVO_COMPILE_NOTICE=0`` in the environment turns the notice off.
    """
    if os.environ.get("EHSERVO_COMPILE_NOTICE", "1") == "0":  # e.g. the test suite's exact-stderr checks
        return False
    cold = sorted({e for e in entries if not loop_cache_warm(*e)})
    if not cold:
        return False
    what = "the simulation loop" if len(cold) == 1 else f"{len(cold)} variants of the simulation loop"
    click.echo(f"compiling {what} once (about {COMPILE_SECONDS * len(cold)} s; later runs load it "
               f"from the cache)", err=True)
    return True


@contextmanager
def working(message: str, *, show: bool) -> Iterator[None]:
    """A spinner with elapsed time on stderr while a long step runs (``show``: terminal only).

    Without a terminal a single line says what is running.
    """
    if not show:
        yield
        return
    if not sys.stderr.isatty():
        click.echo(f"{message} ...", err=True)
        started = time.perf_counter()
        yield
        click.echo(f"{message}: done in {time.perf_counter() - started:.1f} s", err=True)
        return
    from rich.console import Console

    with Console(stderr=True).status(message):
        yield
