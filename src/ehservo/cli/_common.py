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
           "PLANT_STATES", "CONTROLLER_SIGNALS", "CONTROLLER_NAMES", "ESTIMATOR_NAMES", "gains_text", "loop_cache_warm",
           "compiling_notice", "COMPILE_SECONDS", "working", "resolve_controller", "count_range",
           "processes_range", "DEADBAND_HELP", "INTEGRAL_HELP", "parse_deadband_option", "parse_integral_option",
           "resolve_actuator", "FMU_PREFIX", "is_fmu_plant", "fmu_plant", "INTEGRATOR_NAMES",
           "integrator_options", "check_integrator", "with_file_substeps"]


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
#: states of each plant (``len(Plant.state_names)``) and logged signals of each controller
#: (``len(Controller.signal_names)``), for the size checks made before numba loads;
#: tests/test_cli_hostile2.py checks them against the classes
PLANT_STATES = {"bench": 7, "linear3": 3, "linear5": 5}
CONTROLLER_SIGNALS = {"dsvsc": 4, "ismc": 4, "pid": 1, "smc": 3, "stsmc": 4, "tsmc": 4}
#: ehservo.model.integrator.INTEGRATORS (sorted)
INTEGRATOR_NAMES = ("dp54", "rk4")


def integrator_options(command):
    """``--integrator``, ``--substeps`` and ``--tol`` of a command that runs the bench."""
    for option in reversed((
        click.option("--integrator", type=click.Choice(INTEGRATOR_NAMES),
                     help="Nonlinear plants: dp54 (default; adaptive, error control) or rk4 (fixed "
                          "sub-steps, the earlier default; --substeps alone selects it; docs/bench.md)."),
        click.option("--substeps", type=count_range("substeps"),
                     help="RK4 sub-steps per period (--integrator rk4; default 10 on the bench)."),
        click.option("--tol", type=float,
                     help="Error tolerance of dp54 per state scale (default 1e-7; docs/bench.md)."),
    )):
        command = option(command)
    return command


def check_integrator(integrator: str | None, substeps: int | None, tol: float | None) -> None:
    """``--integrator``, ``--substeps``, ``--tol`` consistent (checked before any work)."""
    method = integrator or ("rk4" if substeps is not None else None)
    if substeps is not None and method == "dp54":
        raise UserError("--substeps: only with --integrator rk4 (dp54 takes --tol)")
    if tol is not None:
        if method == "rk4":
            raise UserError("--tol: only with --integrator dp54 (rk4 takes --substeps)")
        if not (0.0 < tol <= 0.1):  # NaN fails too
            raise UserError(f"--tol: must be in (0, 0.1] (got {tol!r})")


def with_file_substeps(integrator: str | None, substeps: int | None, tol: float | None,
                       file_substeps: int | None) -> tuple[str | None, int | None, float | None]:
    """``(integrator, substeps, tol)`` of the options, with a parameter file's ``[simulation]
    substeps`` (RK4) used only when no integrator option was given."""
    if (integrator, substeps, tol) == (None, None, None) and file_substeps is not None:
        return None, file_substeps, None
    return integrator, substeps, tol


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
        message = str(exc)  # a parser told the option's name says it already: once is enough
        raise UserError(message if message.startswith(f"{option}:") else f"{option}: {message}") from None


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

def loop_cache_warm(kind: str, family: str, controller: str, cache: Path | None = None) -> bool:
    """Whether numba's on-disk cache holds the loop entry ``run_<kind>__<family>__<controller>``.

    Cheap: looks for numba's index file (``_kernels.run_one__linear__pid-*.nbi``) in the
    cache folder of the current kernel sources (``cache``, default
    ``ehservo.core.cache.cache_dir()``, which hashes every kernel source: about 20 ms, so
    a caller asking about many entries passes it once), without importing numba.
    ``kind`` is ``"one"`` (single runs) or ``"batch"``.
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
    return any(True for _ in ((cache_dir() if cache is None else cache) / sub).glob(pattern))


def compiling_notice(entries: list[tuple[str, str, str]]) -> bool:
    """Say on stderr that loop entries compile now, when their cache is cold; returns whether it did.

    ``entries``: ``(kind, family, controller)`` of every entry the command will run.
    ``EHSERVO_COMPILE_NOTICE=0`` in the environment turns the notice off.
    """
    if os.environ.get("EHSERVO_COMPILE_NOTICE", "1") == "0":  # e.g. the test suite's exact-stderr checks
        return False
    from ehservo.core.cache import cache_dir

    here = cache_dir()  # once: it hashes the kernel sources
    cold = sorted({e for e in entries if not loop_cache_warm(*e, cache=here)})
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


# --------------------------------------------------------------------------- actuator-path stage
#: help texts of the two options (simulate, tune, robustness)
DEADBAND_HELP = ("Dead-band inverse in the actuator path (extension beyond the paper; docs/architecture.md): "
                 "the spool lap it compensates, a fraction of the rated opening ('0.01', '1%'), or 'auto' "
                 "(the bench's spool_lap); optional ',band=20mV' (default 10 % of the dead band); 'off'.")
INTEGRAL_HELP = ("Integral action in the actuator path (extension beyond the paper), for any controller: "
                 "'ki=5' [1/s], optional ',limit=2V' (clamp of the integral term; default u0); 'off'.")


def _items(option: str, text: str) -> list[str]:
    items = [item.strip() for item in gains_text(option, text).split(",")]
    return items


def parse_deadband_option(text: str) -> tuple[str | float, float | None] | None:
    """``--deadband-inverse``: ``None`` for 'off', else ``(lap, band)`` with ``lap`` a fraction
    or ``"auto"`` and ``band`` [V] or ``None``. Checked before numpy loads (one-line errors)."""
    from ehservo.core.units import parse_quantity

    option = "--deadband-inverse"
    first, *rest = _items(option, text)
    if first == "off" and not rest:
        return None
    if first == "auto":
        lap: str | float = "auto"
    else:
        try:
            lap = float(first[:-1]) / 100.0 if first.endswith("%") else float(first)
        except ValueError:
            raise UserError(f"{option}: {first!r} is not a lap; write a fraction of the rated opening "
                            f"('0.01' or '1%'), 'auto' or 'off'") from None
        if not (0.0 < lap < 1.0):
            raise UserError(f"{option}: the lap must lie in (0, 1) of the rated opening (an overlap; got {first})")
    band = None
    for item in rest:
        key, sep, value = item.partition("=")
        if key.strip() != "band" or not sep:
            raise UserError(f"{option}: unknown item {item!r}; known: band=VOLTAGE (e.g. band=20mV)")
        band = option_value(lambda v: parse_quantity(v, "voltage", name="band"), option, value.strip())
        if not band > 0:
            raise UserError(f"{option}: band must be > 0 V (got {value.strip()})")
    return lap, band


def parse_integral_option(text: str) -> tuple[float, float | None] | None:
    """``--integral``: ``None`` for 'off', else ``(ki [1/s], limit [V] or None)``."""
    from ehservo.core.units import parse_quantity

    option = "--integral"
    items = _items(option, text)
    if items == ["off"]:
        return None
    values: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if key not in ("ki", "limit") or not sep:
            raise UserError(f"{option}: unknown item {item!r}; write 'ki=5' or 'ki=5,limit=2V'")
        if key in values:
            raise UserError(f"{option}: {key} given twice")
        values[key] = value.strip()
    if "ki" not in values:
        raise UserError(f"{option}: needs ki=... [1/s] (e.g. 'ki=5')")
    try:
        ki = float(values["ki"])
    except ValueError:
        raise UserError(f"{option}: ki must be a number [1/s] (got {values['ki']!r})") from None
    if not (ki > 0 and ki < float("inf")):
        raise UserError(f"{option}: ki must be > 0 and finite [1/s] (got {values['ki']})")
    limit = None
    if "limit" in values:
        limit = option_value(lambda v: parse_quantity(v, "voltage", name="limit"), option, values["limit"])
        if not limit > 0:
            raise UserError(f"{option}: limit must be > 0 V (got {values['limit']})")
    return ki, limit


def resolve_actuator(deadband, integral, plant, base=None, *, deadband_given: bool = False,
                     integral_given: bool = False):
    """The ``Actuator`` of a run: ``base`` (a run.json's or a parameter file's, or None) with the
    parts the options give replaced (``deadband`` / ``integral`` as parsed by the two functions
    above; ``*_given``: the option was typed, so ``None`` means 'off'). ``None`` when off."""
    from ehservo.sim.actuator import Actuator, lap_voltage

    stage = base if base is not None else Actuator()
    changes: dict = {}
    if deadband_given:
        if deadband is None:
            changes.update(deadband=0.0, band=None)
        else:
            lap, band = deadband
            if lap == "auto":
                bench = getattr(plant, "bench", None)
                lap = getattr(bench, "spool_lap", None)
                if lap is None:
                    raise UserError(f"--deadband-inverse: auto takes the bench's spool_lap; the {plant.name} plant "
                                    f"has none (give the lap, e.g. 0.01)")
                if not lap > 0:
                    raise UserError(f"--deadband-inverse: auto: the plant's spool_lap is {lap:g} (no overlap, no "
                                    f"dead band to invert); give a lap or leave the option out")
            bench = getattr(plant, "bench", None)
            rated = bench.rated_current if bench is not None else plant.params.Ka * plant.params.u0
            changes.update(deadband=lap_voltage(lap, rated, plant.params.Ka), band=band)
    if integral_given:
        if integral is None:
            changes.update(ki=0.0, integral_limit=None)
        else:
            changes.update(ki=integral[0], integral_limit=integral[1])
    import dataclasses

    try:
        stage = dataclasses.replace(stage, **changes)
    except ValueError as exc:
        raise UserError(f"--deadband-inverse/--integral: {exc}") from None
    return None if stage.is_off else stage


def plant_from_file(plant: str | None, params: Path | None, file: dict | None = None) -> str:
    """The plant of a command: ``--plant``, else the one a ``--params`` file was tuned on
    (``[tuning] plant``), else ``bench`` when the file has a ``[bench]`` table (e.g. an
    ``identified.toml``), else ``linear3``. ``file``: the file as read, if it was."""
    if plant is not None:
        return plant
    if params is None:
        return "linear3"
    if file is None:
        from ehservo.sim.config import read_params_file

        file = option_value(read_params_file, "--params", params)
    if file.get("plant"):
        return file["plant"]
    return "bench" if file.get("bench") is not None else "linear3"
# --------------------------------------------------------------------------- FMU plants
#: the prefix of ``--plant fmu:PATH.fmu`` (any co-simulation FMU, ehservo.export.fmu_plant)
FMU_PREFIX = "fmu:"


def is_fmu_plant(plant: str | None) -> bool:
    """Whether ``--plant`` names an FMU (``fmu:PATH``)."""
    return plant is not None and plant.startswith(FMU_PREFIX)


def fmu_plant(plant: str, fmu_io: str | None):
    """The ``FmuPlant`` of ``--plant fmu:PATH`` with ``--fmu-io``; one-line ``UserError``s (needs fmpy)."""
    import importlib.util

    path = plant[len(FMU_PREFIX):]
    if not path:
        raise UserError("--plant: write fmu:PATH.fmu")
    if importlib.util.find_spec("fmpy") is None:
        raise UserError("--plant fmu: needs fmpy; pip install 'ehservo[fmi]'")
    from ehservo.export.fmu_plant import FmuPlant, parse_fmu_io

    io = option_value(parse_fmu_io, "--fmu-io", fmu_io)
    try:
        return FmuPlant(Path(path), io)
    except ValueError as exc:
        raise UserError(str(exc)) from None
