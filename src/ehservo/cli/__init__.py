"""The ``ehservo`` command line: thin wrappers that parse, validate, call and write.

Every user error (unknown plant, unit-less length, bad parameter file, a run
too large for memory ...) is printed as one line ``error: ...`` on stderr with
exit status 2; Ctrl-C prints ``error: interrupted`` with status 130, SIGTERM
``error: terminated`` with status 143 (128 + 15), both after the command's
partial output and worker processes are removed. Only
click loads at import: the numerical libraries load inside the commands,
after their options are parsed and checked.
"""

from __future__ import annotations

import _thread
import gc
import os
import signal
import sys
import threading

# Before numpy loads: on a busy 2-core machine OpenBLAS's threads (woken by each
# small LAPACK call: ZOH expm, Lyapunov solves, observer design) compete with the
# numba loop, up to 4x slower cost evaluations (benchmarks/bench_tuning.py); one
# BLAS thread avoids that for every command. The user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click  # noqa: E402

from ehservo.cli._common import UserError, app  # noqa: E402

# the commands register themselves on ``app``
from ehservo.cli import excite, identify, params, reproduce, simulate, tune  # noqa: E402,F401
from ehservo.cli import robustness  # noqa: E402,F401
from ehservo.cli import export  # noqa: E402,F401

__all__ = ["app", "main", "UserError"]


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _is_simulation_error(exc: BaseException) -> bool:
    """``SimulationError`` without importing the simulation module (and numba) to ask."""
    module = sys.modules.get("ehservo.sim.simulation")
    return module is not None and isinstance(exc, getattr(module, "SimulationError", ()))


class _Interrupted(BaseException):
    """Ctrl-C, raised by our SIGINT handler: click turns a ``KeyboardInterrupt`` into an
    empty line plus ``Abort``; this passes through it to the one line ``error: interrupted``."""


class _Terminated(_Interrupted):
    """SIGTERM (``kill``, a job scheduler, a container stop): unwinds as Ctrl-C does."""


def _on_sigint(signum, frame) -> None:
    raise _Terminated if signum == signal.SIGTERM else _Interrupted


def _unraisable(previous):
    """An interrupt raised inside a finaliser (``__del__``) is swallowed by Python with a
    traceback on stderr: deliver it again, outside the finaliser, instead.

    Not from the hook itself: a signal raised there runs the handler at once, still inside
    the hook, and that exception is swallowed too ("Exception ignored in
    sys.unraisablehook", with a traceback). A timer thread trips SIGINT again 20 ms
    later, when the main thread is back in ordinary code; a daemon, so that a process
    which finishes first is not held up (it then exits normally).
    """

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, _Interrupted):
            signum = signal.SIGTERM if isinstance(unraisable.exc_value, _Terminated) else signal.SIGINT
            timer = threading.Timer(0.02, _thread.interrupt_main, args=(signum,))
            timer.daemon = True
            timer.start()
        else:
            previous(unraisable)

    return hook


def main(argv: list[str] | None = None) -> None:
    """Console entry point: run the app, turning user errors into one line and exit 2."""
    previous = signal.getsignal(signal.SIGINT)
    ours = previous is signal.default_int_handler and threading.current_thread() is threading.main_thread()
    previous_term = signal.getsignal(signal.SIGTERM)
    term = previous_term in (signal.SIG_DFL, None) and threading.current_thread() is threading.main_thread()
    hook = sys.unraisablehook
    if ours:
        signal.signal(signal.SIGINT, _on_sigint)
        sys.unraisablehook = _unraisable(hook)
    if term:
        signal.signal(signal.SIGTERM, _on_sigint)
    try:
        _main(argv)
    finally:
        if ours:
            signal.signal(signal.SIGINT, previous)
            sys.unraisablehook = hook
        if term:
            signal.signal(signal.SIGTERM, previous_term)
        if argv is None:  # the console command: the process ends now; its last garbage
            # collections would walk every object still alive (0.3 s after a reproduce)
            gc.freeze()


def _interrupt_behind(exc: BaseException) -> _Interrupted | None:
    """The interrupt an exception was raised while handling, if any: code unwinding from
    Ctrl-C or SIGTERM (a ``finally`` re-importing a module whose import the signal cut
    short, say) must still end as the interrupt, not as a traceback."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, _Interrupted):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None


def _main(argv: list[str] | None) -> None:
    try:
        try:
            code = app.main(args=argv, prog_name="ehservo", standalone_mode=False)
        except Exception as exc:
            interrupt = _interrupt_behind(exc)
            if interrupt is None:
                raise
            raise interrupt from None
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except _Terminated:
        click.echo("error: terminated", err=True)
        sys.exit(143)
    except (_Interrupted, click.exceptions.Abort, KeyboardInterrupt):
        click.echo("error: interrupted", err=True)
        sys.exit(130)
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else "usage: ehservo COMMAND [OPTIONS]")
        sys.exit(0)
    except click.exceptions.UsageError as exc:
        click.echo(f"error: {_one_line(exc.format_message())}", err=True)
        sys.exit(2)
    except MemoryError:
        click.echo("error: out of memory; shorten the run, lengthen --ts or lower the batch size "
                   "(EHSERVO_MEMORY_LIMIT sets the limit checked before a run)", err=True)
        sys.exit(2)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"error: {where}{exc.strerror or _one_line(exc)}", err=True)
        sys.exit(2)
    except Exception as exc:
        if isinstance(exc, (UserError, ValueError)) or _is_simulation_error(exc):
            click.echo(f"error: {_one_line(exc)}", err=True)
            sys.exit(2)
        raise
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
