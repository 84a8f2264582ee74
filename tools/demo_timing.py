#!/usr/bin/env python
"""Warm `dms demo` wall time with and without the forked render process (dms.cli.VideoProcess), in alternating runs.

    python tools/demo_timing.py [--rounds 4] [--out DIR]

Each run is a fresh process, as `dms demo` is for a user; 'inline' forces the old path (everything in one process).
Run it on an otherwise idle machine, after one `dms demo` has filled the caption and audio caches."""
from __future__ import annotations
import argparse, statistics, subprocess, sys, tempfile, time

CODE = ("import sys; from dms import cli\n"
        "if sys.argv[1] == 'inline': cli.VideoProcess.available = staticmethod(lambda: False)\n"
        "sys.exit(cli.main(['demo', '--out', sys.argv[2], '--quiet']))")

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=4, help="pairs of runs (default 4)")
    ap.add_argument("--out", default=None, help="folder for the demo files (default: a temporary one)")
    a = ap.parse_args(argv)
    out = a.out or tempfile.mkdtemp(prefix="dms_demo_timing_")
    times = {"inline": [], "forked": []}
    for r in range(a.rounds):
        for mode in times:
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", CODE, mode, out], check=True, capture_output=True)
            times[mode].append(time.perf_counter() - t)
            print(f"round {r + 1} {mode}: {times[mode][-1]:.2f} s", flush=True)
    for mode, ts in times.items(): print(f"{mode}: median {statistics.median(ts):.2f} s of {', '.join(f'{t:.2f}' for t in ts)}")
    return 0

if __name__ == "__main__":
    sys.exit(main())
