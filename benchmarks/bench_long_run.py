"""A long run: T = 3600 s simulated, four robots, lock-step on ``dds`` (issue 11, item 8).

The shipped parallel parking task for one simulated hour (14,400 steps, N + 2 processes).
Every process's resident memory, threads and open files are read from ``/proc`` after warm-up
(25 % of the steps), at 50 % and 75 % and near the end (95 %) and printed; the bar is the one of
``tests/test_long_run.py`` (which runs the same code for T = 200 s): RSS within 10 % of its
warm-up value, the same threads, no more open files; afterwards no process of the run is left.

    .venv/bin/python benchmarks/bench_long_run.py [--duration 3600]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# the very code of tests/test_long_run.py (its bar, its watch), run for longer: the tests are not installed,
# so `python benchmarks/bench_long_run.py` (what `make bench` runs) finds them from the checkout's root
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.test_dds_engine import processes_of  # noqa: E402
from tests.test_long_run import long_run  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds")
    args = ap.parse_args()
    t0 = time.monotonic()
    rec, watch = long_run(args.duration)
    wall = time.monotonic() - t0
    print(f"T = {args.duration:g} s simulated, {rec.steps_done} steps, {wall:.0f} s wall "
          f"({rec.steps_done * rec.scenario.controller.dt / wall:.1f}x real time), complete: {rec.complete}")
    if rec.error:
        print(f"  error: {rec.error}")
    print(watch.table())
    problems = watch.problems() if len(watch.at) == len(watch.marks) else ["the run ended before the last mark"]
    left = processes_of(rec.dds["run_id"])
    if left:
        problems.append(f"processes left: {left}")
    for p in problems:
        print(f"  FAIL {p}")
    ok = rec.complete and not problems
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
