"""Whole runs on the ``dds`` engine: separate processes, real DDS on loopback, the netem layer.

Standards of issue 4: lossless lock-step reproduces ``inproc`` to 1e-12 with a
received fraction of 1.0; under seeded 10 % Bernoulli loss with ``no-wait`` the
paper example converges and the received fraction matches the profile within
±2 points; a failing process or Ctrl-C stops every process (no orphans); the
process commands work on their own (as on separate machines); realtime pacing
keeps one δt of wall clock per step. Each test leases its own domain id.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.config import dump_scenario, validate_scenario
from cosim.engines.dds import run_dds
from cosim.engines.inproc import run_inproc
from cosim.recorder import samples_file
from cosim.runner import run_scenario
from netem.ddsconfig import DomainLease
from tests.conftest import SCENARIOS, scenario_doc

pytestmark = [pytest.mark.dds, pytest.mark.slow]

EXACT = {"model": "exact_unicycle"}


def paper(**changes):
    return validate_scenario(scenario_doc("paper_example_n2", plant=EXACT, **changes))


def processes_of(run_id: str) -> list[int]:
    """Pids of live processes whose command line names this run (children of a launcher)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if run_id.encode() in cmd:
            try:
                if (d / "stat").read_text().split(")")[-1].split()[0] != "Z":
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


def test_lossless_lockstep_dds_reproduces_inproc(tmp_path):
    s_in = paper()
    s_dds = paper(engine="dds")
    ref = run_inproc(s_in)
    rec, out = run_scenario(s_dds, tmp_path / "run", progress=False)
    assert rec.complete, rec.error
    assert rec.steps_done == ref.steps_done == 800
    for a, b in ((rec.poses, ref.poses), (rec.inputs, ref.inputs), (rec.costs, ref.costs)):
        assert np.max(np.abs(a - b)) <= 1e-12
    sm = json.loads((out / "summary.json").read_text())
    assert sm["engine"] == "dds" and sm["received_fraction"] == 1.0
    assert sm["final_cost"] <= 1e-15
    for a in sm["agents"]:
        assert a["received_fraction"] == 1.0 and a["deadline_misses"] == 0 and a["wall_time_s"] > 0
    # the recorder saw every sample the senders say they published
    rs = sm["recorder"]
    assert rs["complete_capture"] and not rs["missed"]
    a0 = sm["agents"][0]  # a wait-policy re-send (a slow peer on a busy host) is published too
    assert rs["topics"]["candidate"]["agent0"]["received"] == a0["sent"] + a0["resends"] == a0["published"]["candidate"]
    assert rs["topics"]["pose"]["sim"]["received"] == rs["topics"]["pose"]["sim"]["published"] == 2 * 801
    cand = pd.read_parquet(out / samples_file("candidate"))
    assert len(cand) == sum(a["published"]["candidate"] for a in sm["agents"]) >= 4800
    assert set(cand["codec"]) == {1}  # identity/float64 (agents.codecs.CODEC_IDS)
    # a recorded candidate is the agent's message: decode one and find it in the trajectory
    first = cand[(cand.sender == 0) & (cand.k == 0) & (cand.p == 2)].iloc[0]
    assert np.frombuffer(first["code"], dtype=np.float64).shape == (40,)
    assert (cand.recv_ns >= cand.src_ns).all()
    inputs = pd.read_parquet(out / samples_file("input"))
    u0 = inputs[(inputs.robot == 0)].sort_values("k")[["v", "omega"]].to_numpy()
    assert np.array_equal(u0, rec.inputs[:, 0])
    assert (out / "logs" / "agent1.log").is_file()
    assert sm["dds"]["launch_to_ready_s"] < 20 and all(c == 0 for c in sm["dds"]["exit_codes"].values())


def test_ten_percent_loss_no_wait_converges_and_receives_ninety_percent():
    s = paper(engine="dds", network="bernoulli_10", policy={"name": "no-wait"}, duration_s=100)
    rec = run_dds(s)
    sm = rec.summary()
    assert rec.complete, rec.error
    assert sm["final_cost"] <= 1e-10
    assert abs(sm["received_fraction"] - (1 - s.network.loss.mean_rate)) <= 0.02
    agents = sm["agents"]
    assert sum(a["deadline_misses"] for a in agents) > 0
    assert sum(a["newer_used"] for a in agents) > 0  # paper 5.3: a newer message is used
    # the relay's links really dropped about 10 % of the candidates
    net = sm["network"]["topics"]["candidate"]
    assert abs(net["lost"] / net["packets"] - 0.1) <= 0.02 and sm["dds"]["relayed"]
    assert sm["recorder"]["complete_capture"]


def test_waiting_over_a_congested_shared_medium_does_not_deadlock():
    """A lost last candidate of a step: its sender must re-send it while it waits for the poses."""
    s = paper(engine="dds", network="congested_wifi", policy={"name": "wait"}, duration_s=40)
    rec = run_dds(s)
    sm = rec.summary()
    assert rec.complete, rec.error
    assert sm["final_cost"] <= 1e-10
    agents = sm["agents"]
    assert all(a["candidate_resends"] > 0 for a in agents) and sum(a["resends"] for a in agents) > 0
    assert 0.9 <= sm["received_fraction"] < 1.0
    # one shared medium for the whole run: every sample of every node went over it
    assert sm["network"]["medium"]["samples"] == sm["network"]["relay"]["offered"] > 0


def test_a_failing_process_stops_all_of_them(tmp_path):
    wrapper = tmp_path / "python"
    wrapper.write_text(f"""#!/bin/sh
case "$*" in *"--robot 1 "*) echo "simulated crash of agent 1"; exit 3;; esac
exec {sys.executable} "$@"
""")
    wrapper.chmod(0o755)
    t0 = time.monotonic()
    rec = run_dds(paper(engine="dds"), python=str(wrapper), grace_s=3.0)
    took = time.monotonic() - t0
    run_id = rec.dds["run_id"]
    assert not rec.complete
    assert "agent1 exited with code 3" in rec.error and "simulated crash" in rec.error
    assert all(c is not None for c in rec.dds["exit_codes"].values())
    assert processes_of(run_id) == []
    assert took < 25.0


def start_dds_run(out, *settings: str, text: bool = True) -> subprocess.Popen:
    """``dmpc run`` of the paper example on dds with the exact plant (and ``settings`` as --set), as its
    own process group, its output in one pipe."""
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(SCENARIOS / "paper_example_n2.yaml"), "--quiet",
           "--set", "engine=dds", "--set", "plant.model=exact_unicycle", "--out", str(out)]
    for kv in settings:
        cmd += ["--set", kv]
    return subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=text)


def launched_run(parent: int, timeout_s: float) -> tuple[int, str]:
    """(domain id, run id) of the run a launcher process started, read off its children's command lines."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for d in Path("/proc").iterdir():
            try:
                stat = (d / "stat").read_text().split(")")[-1].split()
                cmd = [a.decode() for a in (d / "cmdline").read_bytes().split(b"\0")]
            except OSError:
                continue
            if int(stat[1]) == parent and "sim" in cmd and "--domain" in cmd:
                return int(cmd[cmd.index("--domain") + 1]), cmd[cmd.index("--run-id") + 1]
        time.sleep(0.1)
    raise AssertionError(f"launcher {parent} started no simulator within {timeout_s} s")


def wait_progress(domain: int, run_id: str, steps: int, timeout_s: float) -> int:
    """Join the run on DDS as an observer and wait until the simulator announced ``steps`` steps."""
    from netem.dds import Node
    from netem.topology import Roster

    with Node("observer", 0, Roster(2), domain_id=domain, run_id=run_id) as node:
        end = time.monotonic() + timeout_s
        while node.progress_k < steps and time.monotonic() < end:
            node.sleep(0.05)
        return node.progress_k


def test_ctrl_c_stops_every_process(tmp_path):
    out = tmp_path / "run"
    proc = start_dds_run(out, "pacing=realtime", text=False)
    # started and running (realtime: 200 s to go): seen on DDS, however loaded the host is
    assert wait_progress(*launched_run(proc.pid, 60.0), steps=8, timeout_s=60.0) >= 8
    assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal sends on Ctrl-C
    try:
        text, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, text
    sm = json.loads((out / "summary.json").read_text())
    assert sm["complete"] is False and "interrupted" in sm["error"]
    assert sm["steps"] > 0
    time.sleep(0.5)
    assert processes_of(sm["dds"]["run_id"]) == []


def test_process_commands_run_on_their_own(tmp_path):
    """dmpc sim / agent / record started separately (as on separate machines) make one run directory."""
    s = paper(duration_s=20)
    cfg = tmp_path / "scenario.yaml"
    cfg.write_text(dump_scenario(s))
    ref = run_inproc(s)
    out = tmp_path / "run"
    with DomainLease() as lease:
        common = ["--domain", str(lease.domain_id), "--run-id", "manual41", "--ready-timeout", "20"]
        cli = [sys.executable, "-m", "cosim.cli"]
        procs = [subprocess.Popen(cli + ["record", str(cfg), "--out", str(out)] + common)]
        procs += [subprocess.Popen(cli + ["agent", str(cfg), "--robot", str(i)] + common) for i in range(2)]
        procs.append(subprocess.Popen(cli + ["sim", str(cfg)] + common))
        try:
            codes = [p.wait(60) for p in procs]
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
    assert codes == [0, 0, 0, 0]
    sm = json.loads((out / "summary.json").read_text())
    assert sm["complete"] and sm["received_fraction"] == 1.0 and sm["recorder"]["complete_capture"]
    traj = pd.read_parquet(out / "trajectory.parquet")
    ref_traj = ref.trajectory_frame()
    assert np.max(np.abs(traj[["x", "y", "theta"]].to_numpy() - ref_traj[["x", "y", "theta"]].to_numpy())) <= 1e-12
    assert (out / samples_file("pose")).is_file()


def test_realtime_pacing_keeps_one_dt_per_step():
    s = paper(engine="dds", pacing="realtime", duration_s=5)
    ref = run_inproc(paper(duration_s=5))
    rec = run_dds(s)
    assert rec.complete, rec.error
    assert rec.dds["input_misses"] == 0
    assert abs(rec.wall_time_s - 5.0) <= 0.05 * 5.0
    # an ideal network and fast agents: the same numbers as lock-step
    assert np.max(np.abs(rec.poses - ref.poses)) <= 1e-12


def test_dds_points_of_a_sweep_run_one_at_a_time_and_equal_inproc(tmp_path):
    """Issue 10 item 2: ``engine: dds`` may be swept. Two pool workers, but one dds run per host at a time
    (each with its own domain lease); lossless lock-step, so every dds row equals its inproc row."""
    from cosim.cli import main as dmpc

    spec = tmp_path / "spec.yaml"
    spec.write_text(json.dumps({"name": "dds_in_sweep", "base": "paper_example_n2",
                                "set": ["duration_s=5", "plant={model: exact_unicycle}"],
                                "grid": {"engine": ["inproc", "dds"], "codec.dtype": ["float64", "float16"]}}))
    assert dmpc(["sweep", str(spec), "--workers", "2", "--out", str(tmp_path / "sweep")]) == 0
    table = pd.read_parquet(tmp_path / "sweep" / "table.parquet")
    assert len(table) == 4 and table["error"].isna().all() and table["complete"].all()
    dds = table[table["engine"] == "dds"].sort_values("dds.started_unix")
    assert len(dds) == 2
    assert dds["dds.ended_unix"].iloc[0] <= dds["dds.started_unix"].iloc[1]  # not side by side
    assert dds["dds.domain_id"].notna().all()
    same = ["final_cost", "received_fraction", "final_position_error_m.0", "final_position_error_m.1", "steps"]
    for dtype in ("float64", "float16"):
        rows = table[table["codec.dtype"] == dtype].set_index("engine")
        assert rows.loc["dds", same].tolist() == rows.loc["inproc", same].tolist(), dtype
        assert rows.loc["dds", "received_fraction"] == 1.0
