"""Warm ``ehservo reproduce`` of two source trees, interleaved (old, new, old, new ...): the wall-time ratio.

Interleaving makes the two sides share the machine's load. Each tree needs a warm numba
cache (run ``ehservo reproduce`` once with it first). Prints every run with the load
average before and after, the medians and the ratio of medians.

Usage::

    git archive BASE | (mkdir -p /tmp/old && tar -x -C /tmp/old)
    python benchmarks/interleave_reproduce.py --old /tmp/old/src --new src --repeat 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the base tree's src folder")
    ap.add_argument("--new", default="src", help="this tree's src folder")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    trees = {"old": str(Path(args.old).resolve()), "new": str(Path(args.new).resolve())}
    times: dict[str, list[float]] = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for name, src in trees.items():
                env = dict(os.environ, PYTHONPATH=src, EHSERVO_COMPILE_NOTICE="0")
                before = os.getloadavg()[0]
                start = time.perf_counter()
                proc = subprocess.run([sys.executable, "-m", "ehservo.cli", "reproduce", "--quiet", "--out",
                                       str(Path(tmp) / name)], env=env, capture_output=True, text=True)
                wall = time.perf_counter() - start
                if proc.returncode != 0:
                    raise SystemExit(f"{name}: exit {proc.returncode}: {proc.stderr.strip()}")
                times[name].append(wall)
                print(f"{name} run {i}: {wall:.1f} s (load {before:.2f} -> {os.getloadavg()[0]:.2f})", flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"median old {med['old']:.1f} s, new {med['new']:.1f} s, ratio {med['new'] / med['old']:.3f}")


if __name__ == "__main__":
    main()
