"""Start-up of the ``ehservo`` command: ``--help``, an option error, and (``--cold``) first contact.

Each case runs the installed command in a new process (``subprocess``) and
reports the median and the range of wall times over ``--repeat`` runs:

* ``ehservo --help`` (target: under 0.5 s; only click loads);
* ``ehservo simulate --plant linear9`` (an option error, refused before numpy loads);
* ``ehservo simulate --duration 1`` with the numba cache warm (loads the compiled loop);
* with ``--cold``: the same run with an empty ``NUMBA_CACHE_DIR`` (the one-off
  compilation ``compiling the simulation loop once (about N s)`` announces),
  ``ehservo reproduce --scenarios tests/data/reproduce_small.toml`` cold and warm,
  and the paper's study (``ehservo reproduce``) with its bench entries cold, then warm.

Usage::

    python benchmarks/bench_cli_startup.py [--repeat 10] [--cold]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _command() -> list[str]:
    exe = shutil.which("ehservo", path=str(Path(sys.executable).parent)) or shutil.which("ehservo")
    return [exe] if exe else [sys.executable, "-m", "ehservo.cli"]


def _time(args: list[str], *, env: dict[str, str] | None = None, expect: int = 0) -> float:
    started = time.perf_counter()
    proc = subprocess.run(_command() + args, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - started
    if proc.returncode != expect:
        raise SystemExit(f"{' '.join(args)}: exit {proc.returncode}, expected {expect}: {proc.stderr.strip()}")
    return wall


def _report(name: str, walls: list[float]) -> None:
    print(f"{name:<58} median {statistics.median(walls):7.3f} s   "
          f"min {min(walls):7.3f} s   max {max(walls):7.3f} s   ({len(walls)} runs)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--cold", action="store_true", help="also time the one-off numba compilation")
    opts = parser.parse_args()
    print(f"command: {' '.join(_command())}; {os.cpu_count()} CPUs; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        _report("ehservo --help", [_time(["--help"]) for _ in range(opts.repeat)])
        _report("ehservo simulate --plant linear9 (option error)",
                [_time(["simulate", "--plant", "linear9"], expect=2) for _ in range(opts.repeat)])
        _time(["simulate", "--duration", "1", "--out", f"{tmp}/warmup"])  # fill the cache
        _report("ehservo simulate --duration 1 (warm cache)",
                [_time(["simulate", "--duration", "1", "--out", f"{tmp}/w{i}"]) for i in range(max(3, opts.repeat // 3))])
        if opts.cold:
            small = str(ROOT / "tests" / "data" / "reproduce_small.toml")
            for i in range(2):
                cache = Path(tmp) / f"cache{i}"
                env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
                _report("ehservo simulate --duration 1 (cold: empty NUMBA_CACHE_DIR)",
                        [_time(["simulate", "--duration", "1", "--out", f"{tmp}/c{i}"], env=env)])
                _report("ehservo reproduce reproduce_small.toml (linear smc entry cold)",
                        [_time(["reproduce", "--scenarios", small, "--quiet", "--out", f"{tmp}/r{i}"], env=env)])
                _report("ehservo reproduce reproduce_small.toml (warm)",
                        [_time(["reproduce", "--scenarios", small, "--quiet", "--out", f"{tmp}/r{i}"], env=env)])
                if i == 0:  # the README's main command, its remaining loop entries cold, then warm
                    _report("ehservo reproduce (paper study; bench entries cold)",
                            [_time(["reproduce", "--quiet", "--out", f"{tmp}/paper"], env=env)])
                    _report("ehservo reproduce (paper study; warm)",
                            [_time(["reproduce", "--quiet", "--out", f"{tmp}/paper"], env=env)])


if __name__ == "__main__":
    main()
