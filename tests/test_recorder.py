"""The recorder cannot miss a sample by design (issue 11, item 1), and losing it loses no data.

Design (docs/architecture.md): every data writer keeps each sample until every reliable reader has
acknowledged it (KeepAll with resource limits: flow control instead of eviction), and the
recorder writes whole part files every second. So a starved recorder only slows the writers down,
and a killed one leaves everything up to its last second readable.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import pandas as pd
import pytest

from cosim.config import validate_scenario
from cosim.runner import run_scenario
from tests.conftest import scenario_doc
from tests.test_dds_engine import launched_run, start_dds_run, wait_progress

pytestmark = [pytest.mark.dds, pytest.mark.slow]


def _hog(stop) -> None:
    x = 0
    while not stop.is_set():
        x = (x * 31 + 7) % 1_000_003


@pytest.fixture
def cpu_hogs():
    """Two busy processes beside the run: on two cores the run's processes fight for every slice."""
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    hogs = [ctx.Process(target=_hog, args=(stop,), daemon=True) for _ in range(2)]
    for h in hogs:
        h.start()
    yield
    stop.set()
    for h in hogs:
        h.join(10)


def test_twenty_loaded_runs_in_a_row_each_capture_every_sample(tmp_path, cpu_hogs):
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}, duration_s=15,
                                       engine="dds"))
    for run in range(20):
        rec, out = run_scenario(s, tmp_path / f"run{run}", progress=False)
        sm = json.loads((out / "summary.json").read_text())
        assert rec.complete, (run, rec.error)
        cap = sm["recorder"]
        assert cap["complete_capture"] and not cap["missed"], (run, cap)
        published = sum(a["published"]["candidate"] for a in sm["agents"])
        assert len(pd.read_parquet(out / "samples_candidate.parquet")) == published
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"run{i}" for i in range(20))  # no scratch left


def _recorder_of(parent: int) -> int:
    for d in Path("/proc").iterdir():
        try:
            stat = (d / "stat").read_text().split(")")[-1].split()
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(stat[1]) == parent and b"record" in cmd:
            return int(d.name)
    raise AssertionError("no recorder")


def test_a_killed_recorder_loses_nothing_it_had_and_the_formation_goes_on(tmp_path):
    out = tmp_path / "run"
    proc = start_dds_run(out, "duration_s=120", "pacing=realtime-wait", "realtime_factor=8")  # 15 s: killable
    try:
        domain, run_id = launched_run(proc.pid, 60.0)
        assert wait_progress(domain, run_id, steps=120, timeout_s=60.0) >= 120
        # the recorder may lag the run (reliable repair of what it missed): kill it once it has written a
        # part file with poses, and remember what was on disk then (parts are whole: written, then renamed)
        parts = _pose_parts(tmp_path, timeout_s=60.0)
        had = pd.concat([pd.read_parquet(p) for p in parts])
        os.kill(_recorder_of(proc.pid), signal.SIGKILL)
        text, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    sm = json.loads((out / "summary.json").read_text())
    assert sm["steps"] == 480 and sm["final_cost"] <= 1e-10, text  # the formation went on to the end
    assert sm["recorder"]["complete_capture"] is False and "recorder" in sm["recorder"]["error"]
    poses = pd.read_parquet(out / "samples_pose.parquet")  # joined from the part files it left
    assert len(had) <= len(poses) < 2 * 481
    assert set(zip(had["k"], had["robot"])) <= set(zip(poses["k"], poses["robot"]))  # nothing it had is lost
    # ... and what it kept is the run's: every recorded pose is the trajectory's pose at that step
    traj = pd.read_parquet(out / "trajectory.parquet").rename(columns={"step": "k"}).set_index(["k", "robot"])
    got = poses.set_index(["k", "robot"])[["x", "y", "theta"]]
    assert (got.to_numpy() == traj.loc[got.index, ["x", "y", "theta"]].to_numpy()).all()


def _pose_parts(root: Path, timeout_s: float) -> list[Path]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        parts = sorted(root.glob(".dmpc-dds-*/samples/samples_pose.part-*.parquet"))
        if parts:
            return parts
        time.sleep(0.05)
    raise AssertionError("the recorder wrote no part file")


def test_joining_a_killed_recorders_parts_keeps_the_whole_ones_and_drops_the_half_written(tmp_path):
    """A recorder killed while writing leaves its whole parts and the .tmp of the one it was writing."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from cosim.recorder import merge_parts

    for j, ks in enumerate(([0, 1], [2, 3]), start=1):
        pq.write_table(pa.table({"k": ks}), tmp_path / f"samples_pose.part-{j:06d}.parquet")
    (tmp_path / "samples_pose.part-000003.parquet.tmp").write_bytes(b"PAR1 half a file")
    out = merge_parts(tmp_path)
    assert pd.read_parquet(out["samples_pose.parquet"]).k.tolist() == [0, 1, 2, 3]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["samples_pose.parquet"]
