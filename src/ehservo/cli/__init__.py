"""The ``ehservo`` command line: thin wrappers that parse, validate, call and write.

Every user error (unknown plant, unit-less length, bad parameter file ...) is
printed as one line ``error: ...`` on stderr with exit status 2.
"""

from __future__ import annotations

import os
import sys

# Before numpy loads: on a busy 2-core machine OpenBLAS's threads (woken by each
# small LAPACK call: ZOH expm, Lyapunov solves, observer design) compete with the
# numba loop, up to 4x slower cost evaluations (benchmarks/bench_tuning.py); one
# BLAS thread avoids that for every command. The user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click  # noqa: E402


from ehservo.cli._common import UserError, app  # noqa: E402

# the commands register themselves on ``app``
from ehservo.cli import reproduce, simulate, tune  # noqa: E402,F401
from ehservo.cli import robustness  # noqa: E402,F401

__all__ = ["app", "main", "UserError"]


def main(argv: list[str] | None = None) -> None:
    """Console entry point: run the app, turning user errors into one line and exit 2."""
    from ehservo.sim.simulation import SimulationError

    try:
        code = app.main(args=argv, prog_name="ehservo", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        sys.exit(130)
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else "usage: ehservo COMMAND [OPTIONS]")
        sys.exit(0)
    except click.exceptions.UsageError as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(2)
    except (UserError, ValueError, SimulationError) as exc:
        click.echo(f"error: {' '.join(str(exc).split())}", err=True)
        sys.exit(2)
    except OSError as exc:
        click.echo(f"error: {exc.filename or ''}: {exc.strerror or exc}".replace("error: : ", "error: "), err=True)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
