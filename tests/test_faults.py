"""Faults on the ``dds`` engine (issue 11, item 3): processes killed, restarted and frozen mid-run.

Each fault is injected through :func:`cosim.engines.dds.run_dds`'s ``monitor`` (it sees the
simulator's progress and signals the children), or on processes started on their own, and each
shows in the run summary's ``faults`` section. The expectations are outcomes, not timings: a robot
that was stopped stays where it was (v = ω = 0 on the exact unicycle moves nothing), a run the
freeze could not change equals the in-process run, the trajectory recovered from the recorder's
samples equals the in-process one, a restarted agent's formation converges again.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from cosim.config import dump_scenario, validate_scenario
from cosim.engines.dds import run_dds
from cosim.engines.inproc import run_inproc
from netem.ddsconfig import DomainLease
from tests.conftest import scenario_doc
from tests.test_dds_engine import processes_of

pytestmark = [pytest.mark.dds, pytest.mark.slow]

EXACT = {"model": "exact_unicycle"}
CARRY_ON = {"on_lost_robot": "carry_on", "hold_s": 3.0}


def paced(factor: float) -> dict:
    """Lock-step waiting at ``factor`` times real time: a fault at step k lands at step k. Unpaced, the
    N = 2 example runs ~500 steps/s, faster than the simulator's 4 progress reports a second, and a
    fault meant for step 30 landed after the last step (seen)."""
    return {"pacing": "realtime-wait", "realtime_factor": factor}


def paper(**changes):
    return validate_scenario(scenario_doc("paper_example_n2", plant=EXACT, **changes))


def no_wait(**changes):
    """The paper example on dds at 4x real time, no-wait with a short deadline (a dead peer costs 0.15 s
    per step)."""
    return paper(**{"engine": "dds", "policy": {"name": "no-wait", "deadline_s": 0.05}, "faults": CARRY_ON,
                    **paced(4.0), **changes})


class Schedule:
    """A ``monitor`` that does each (condition, action) once, in order; ``done`` keeps when (step k)."""

    def __init__(self, *steps):
        self.steps, self.done = list(steps), []

    def __call__(self, run) -> None:
        if len(self.done) < len(self.steps):
            when, action = self.steps[len(self.done)]
            if when(run):
                action(run)
                self.done.append(run.k)


def at_step(k):
    return lambda run: run.k >= k


def kill(name, sig=signal.SIGKILL):
    return lambda run: run.signal(name, sig)


def stationary_after(rec, robot: int, k: int) -> bool:
    """Robot ``robot`` did not move from step k on (its input was v = ω = 0)."""
    z = rec.poses[k: rec.steps_done + 1, robot]
    return bool(np.all(z == z[0])) and bool(np.all(rec.inputs[k: rec.steps_done, robot] == 0.0))


def test_killed_agent_no_wait_carries_on_and_its_robot_stops():
    s = no_wait(duration_s=30)
    sched = Schedule((at_step(30), kill("agent1")))
    rec = run_dds(s, monitor=sched)
    sm = rec.summary()
    assert rec.steps_done == s.steps  # the run went to its end
    f = sm["faults"]
    assert f["lost_robots"] == [1]
    lost = next(e for e in f["robots"] if e["event"] == "lost")
    assert lost["robot"] == 1 and lost["k"] >= sched.done[0] and lost["t_s"] == lost["k"] * s.controller.dt
    assert not any(e["event"] == "rejoined" for e in f["robots"])
    assert [(e["process"], e["code"]) for e in f["processes"]] == [("agent1", -signal.SIGKILL)]
    assert f["held_inputs"][1] == s.steps - lost["k"] and f["held_inputs"][0] == 0
    # held, then stopped: from the step it was lost the robot stands still; the other one drives on
    assert stationary_after(rec, 1, lost["k"])
    assert np.all(np.isfinite(rec.inputs[: lost["k"], 1])) and np.any(rec.inputs[: lost["k"], 1] != 0.0)
    # robot 0 still got fresh inputs from its live agent (how far it drove depends on when the kill landed)
    assert not stationary_after(rec, 0, lost["k"]) and np.any(rec.inputs[lost["k"]: rec.steps_done, 0] != 0.0)
    # not a clean run, and it says why
    assert not sm["complete"] and "robot 1 was lost" in sm["error"] and "no report from agent 1" in sm["error"]
    assert processes_of(rec.dds["run_id"]) == []


def test_restarted_agent_rejoins_from_the_current_poses_and_the_formation_converges():
    s = no_wait(duration_s=60)
    sched = Schedule((at_step(40), kill("agent1")), (at_step(80), lambda run: run.restart("agent1")))
    rec = run_dds(s, monitor=sched)
    sm = rec.summary()
    assert rec.steps_done == s.steps
    f = sm["faults"]
    lost = next(e for e in f["robots"] if e["event"] == "lost")
    back = next(e for e in f["robots"] if e["event"] == "rejoined")
    assert lost["robot"] == back["robot"] == 1 and sched.done[1] <= back["k"] < s.steps
    assert stationary_after(rec, 1, lost["k"]) is False  # it drove again
    assert np.all(rec.inputs[lost["k"]: back["k"], 1] == 0.0)  # stopped while it was away
    # the restarted agent took up the run at the current step, not at 0 (it skipped what it missed)
    restarted = sm["agents"][1]
    assert restarted["steps_run"] < s.steps - back["k"] + 5 and restarted["skipped_steps"] >= back["k"] - 5
    assert rec.dds["exit_codes"]["agent1#2"] == 0 and rec.dds["exit_codes"]["agent1"] == -signal.SIGKILL
    # the formation converged again (undisturbed, the paper example is at ~1e-15 by t = 40 s)
    assert sm["final_cost"] <= 1e-8 and max(sm["final_position_error_m"]) <= 0.01
    assert processes_of(rec.dds["run_id"]) == []


def test_killed_simulator_ends_agents_and_recorder_within_5_s_failed_naming_it(tmp_path):
    """Processes started on their own (robots): nobody but the simulator's silence tells them. Each signs
    off FAILED within 5 s of the kill (seen on DDS), naming the simulator, and exits with code 1 (the
    interpreter's own teardown after that takes seconds more on a loaded host: bounded generously)."""
    from netem.dds import Node
    from netem.messages import ReadyState
    from netem.topology import AGENT, RECORDER, Roster

    s = paper(duration_s=200)
    cfg = tmp_path / "scenario.yaml"
    cfg.write_text(dump_scenario(s))
    peers = [(RECORDER, 0), (AGENT, 0), (AGENT, 1)]
    with DomainLease() as lease, Node("observer", 0, Roster(2), domain_id=lease.domain_id, run_id="simkill") as obs:
        common = ["--domain", str(lease.domain_id), "--run-id", "simkill", "--ready-timeout", "30"]
        cli = [sys.executable, "-m", "cosim.cli"]
        out = dict(stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        others = [subprocess.Popen(cli + ["record", str(cfg), "--samples-dir", str(tmp_path / "samples")] + common,
                                   **out)]
        others += [subprocess.Popen(cli + ["agent", str(cfg), "--robot", str(i)] + common, **out) for i in range(2)]
        sim = subprocess.Popen(cli + ["sim", str(cfg)] + common, **out)
        try:
            end = time.monotonic() + 60.0
            while obs.progress_k < 40 and time.monotonic() < end:
                obs.sleep(0.02)
            assert obs.progress_k >= 40
            sim.kill()
            t_kill = time.monotonic()
            failed, exits = {}, [None] * len(others)
            while (None in exits or len(failed) < 3) and time.monotonic() - t_kill < 30:
                obs.sleep(0.01)
                for p in peers:
                    rd = obs.peer_states.get(p)
                    if p not in failed and rd is not None and rd.state == ReadyState.FAILED:
                        failed[p] = (time.monotonic() - t_kill, rd.detail)
                for i, p in enumerate(others):
                    if exits[i] is None and p.poll() is not None:
                        exits[i] = time.monotonic() - t_kill
            texts = [p.stdout.read() for p in others]
        finally:
            for p in others + [sim]:
                if p.poll() is None:
                    p.kill()
            sim.wait(10)
    assert [p.returncode for p in others] == [1, 1, 1], texts
    assert sorted(failed) == sorted(peers), (failed, texts)
    for p, (after, detail) in failed.items():
        assert after <= 5.0 and "PeerLost" in detail and "sim lost" in detail, (p, after, detail)
    assert max(exits) <= 15.0, exits
    print(f"signed off FAILED after {sorted(a for a, _ in failed.values())} s, exited after {exits} s")
    for text, who in zip(texts, ("dmpc record", "dmpc agent 0", "dmpc agent 1")):
        assert f"{who}: PeerLost" in text and "sim lost" in text, text


def test_killed_simulator_leaves_the_steps_done_from_the_recorder_samples(tmp_path):
    s = paper(engine="dds", duration_s=100, **paced(8.0))
    sched = Schedule((at_step(150), kill("sim")))
    rec = run_dds(s, monitor=sched, work_dir=tmp_path)
    ref = run_inproc(paper(duration_s=100))
    kk = rec.steps_done
    assert sched.done[0] <= kk < s.steps
    assert "sim exited with code -9" in rec.error and "recovered from the recorder's samples" in rec.error
    # what the simulator did before it died, as the recorder saw it: the in-process run's steps
    assert np.max(np.abs(rec.poses[: kk + 1] - ref.poses[: kk + 1])) <= 1e-12
    assert np.max(np.abs(rec.inputs[:kk] - ref.inputs[:kk])) <= 1e-12
    assert np.all(np.isnan(rec.poses[kk + 1:]))
    assert rec.summary()["steps"] == kk and not rec.complete
    assert processes_of(rec.dds["run_id"]) == []


def test_killed_recorder_the_formation_goes_on_and_the_capture_is_incomplete(tmp_path):
    s = paper(engine="dds", duration_s=100, **paced(8.0))
    ref = run_inproc(paper(duration_s=100))
    # a whole part, not the .tmp of one being written (killed then, the recorder leaves no pose file)
    sched = Schedule((lambda run: run.k >= 100 and any(run.samples.glob("samples_pose.part-*.parquet")),
                      kill("recorder")))
    rec = run_dds(s, monitor=sched, work_dir=tmp_path)
    sm = rec.summary()
    assert rec.complete, rec.error
    assert np.max(np.abs(rec.poses - ref.poses)) <= 1e-12
    assert sm["recorder"]["complete_capture"] is False and sm["faults"]["capture_complete"] is False
    assert [(e["process"], e["code"]) for e in sm["faults"]["processes"]] == [("recorder", -signal.SIGKILL)]
    # what it wrote before it died is kept, joined, and is the run's: poses of the steps it saw
    poses = pd.read_parquet(rec.files["samples_pose.parquet"]).drop_duplicates(["k", "robot"])
    assert 0 < len(poses) < 2 * (s.steps + 1)
    assert not list(rec.files["samples_pose.parquet"].parent.glob("*.tmp"))  # no half-written part is left
    k, r = poses.k.to_numpy(), poses.robot.to_numpy()
    assert np.array_equal(poses[["x", "y", "theta"]].to_numpy(), ref.poses[k, r])


def freeze(name, seconds):
    """Actions: SIGSTOP ``name``, then SIGCONT it ``seconds`` later (wall clock)."""
    t = {}

    def stop(run):
        run.signal(name, signal.SIGSTOP)
        t["stopped"] = time.monotonic()

    return stop, (lambda run: time.monotonic() - t["stopped"] >= seconds), kill(name, signal.SIGCONT)


def test_frozen_agent_no_wait_realtime_rides_through_and_the_run_is_not_clean():
    s = no_wait(duration_s=30, pacing="realtime", realtime_factor=1.0,
                faults={"on_lost_robot": "carry_on", "hold_s": 2.0})
    stop, later, cont = freeze("agent1", 10.0)
    sched = Schedule((at_step(20), stop), (later, cont))
    rec = run_dds(s, monitor=sched)
    sm = rec.summary()
    assert rec.steps_done == s.steps and len(sched.done) == 2
    f = sm["faults"]
    lost = next(e for e in f["robots"] if e["event"] == "lost")
    back = next(e for e in f["robots"] if e["event"] == "rejoined")
    hold_steps = int(2.0 / s.controller.dt)
    # held for hold_s of steps, then stopped until it answered again
    assert f["held_inputs"][1] >= back["k"] - lost["k"] + hold_steps - 1
    assert np.all(rec.inputs[lost["k"]: back["k"], 1] == 0.0)
    assert np.all(rec.inputs[lost["k"] - hold_steps + 1: lost["k"], 1] == rec.inputs[lost["k"] - hold_steps, 1])
    assert f["processes"] == []  # nobody died
    assert not sm["complete"] and "inputs held" in sm["error"] and "robot 1 was lost" in sm["error"]
    assert all(a.get("error") is None for a in sm["agents"])


def test_frozen_agent_with_wait_stays_within_max_wait_and_changes_nothing():
    s = paper(engine="dds", duration_s=20, policy={"name": "wait", "max_wait_s": 20.0}, **paced(4.0))
    stop, later, cont = freeze("agent1", 10.0)
    sched = Schedule((at_step(20), stop), (later, cont))
    t0 = time.monotonic()
    rec = run_dds(s, monitor=sched)
    ref = run_inproc(paper(duration_s=20, policy={"name": "wait", "max_wait_s": 20.0}))
    assert len(sched.done) == 2 and time.monotonic() - t0 >= 10.0
    assert rec.complete, rec.error
    assert np.max(np.abs(rec.poses - ref.poses)) <= 1e-12  # lock-step waited: the same run
    assert all(a["round_ms_max"] <= 20.0e3 for a in rec.agents)
    assert rec.faults["held_inputs"] == [0, 0] and rec.faults["lost_robots"] == []


def test_fault_settings_are_validated():
    from dmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="faults.on_lost_robot"):
        paper(faults={"on_lost_robot": "maybe"})
    with pytest.raises(ConfigError, match="faults.hold_s"):
        paper(faults={"hold_s": 0})
    assert json.loads(json.dumps(paper().faults.model_dump())) == {"on_lost_robot": "stop", "hold_s": 2.0}
