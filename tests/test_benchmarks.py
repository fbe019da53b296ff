"""Every benchmark starts the way ``make bench`` runs it: ``python benchmarks/bench_X.py`` from the
checkout's root, with nothing on ``PYTHONPATH`` (bench_ns3 and bench_long_run once imported ``tests``,
which is not installed, and failed before measuring anything)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHES = sorted((ROOT / "benchmarks").glob("bench_*.py"))


def test_there_are_benchmarks():
    assert len(BENCHES) >= 8


@pytest.mark.parametrize("bench", BENCHES, ids=lambda p: p.stem)
def test_a_benchmark_starts_as_make_bench_runs_it(bench):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, str(bench.relative_to(ROOT)), "--help"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "usage:" in out.stdout
