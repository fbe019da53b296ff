"""Strangers on the domain (issue 11, item 6): a flood of bad samples leaves the run's result unchanged,
and a forged sample that cannot be told from a real one is noticed, not silently applied.

A stranger process joins a live lock-step ``dds`` run (its domain and partition read off the
launched processes' command lines) and publishes with the project's own types. The reference
is the same scenario on ``inproc``: a lossless lock-step DDS run equals it bit for bit.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from cosim.config import validate_scenario
from cosim.engines.inproc import run_inproc
from tests.conftest import scenario_doc
from tests.test_dds_engine import launched_run, start_dds_run, wait_progress

pytestmark = [pytest.mark.dds, pytest.mark.slow]

STRANGER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.pub import DataWriter, Publisher
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
    from netem.dds_types import TOPICS, Candidate, Input
    from netem.ddsconfig import DdsNetwork
    from netem.wire import decode
    domain, run_id, mode, count = int(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
    dom = Domain(domain, DdsNetwork.loopback(16).xml())
    dp = DomainParticipant(domain)
    pub = Publisher(dp, Qos(Policy.Partition([f"dmpc-{run_id}"])))
    keep_all = Qos(Policy.Reliability.Reliable(duration(seconds=5)), Policy.History.KeepAll)  # every sample delivered
    w = {t: DataWriter(pub, Topic(dp, TOPICS[t][0], TOPICS[t][1]), keep_all) for t in ("candidate", "input")}
    end = time.monotonic() + 10
    while min(x.get_publication_matched_status().current_count for x in w.values()) < 1 and time.monotonic() < end:
        time.sleep(0.01)
    rng = np.random.default_rng(1)
    good_u = np.full(40, 0.1).tobytes()
    if mode == "forge":  # well-formed candidates of robot 1 for the step the run is at: indistinguishable
        from cyclonedds.sub import DataReader, Subscriber
        from agents.codecs import IdentityCodec
        ident = IdentityCodec(20)
        sub = Subscriber(dp, Qos(Policy.Partition([f"dmpc-{run_id}"])))
        poses = DataReader(sub, Topic(dp, TOPICS["pose"][0], TOPICS["pose"][1]), keep_all)
        sent, end = 0, time.monotonic() + 60
        while sent < count and time.monotonic() < end:
            for pose in poses.take(64):
                if pose.sample_info.valid_data and pose.robot == 0:
                    for p in range(3):
                        w["candidate"].write(Candidate(sender=1, k=pose.k, p=p, codec=ident.wire_id,
                                                       model=ident.fingerprint, code=ident.pack(np.zeros((20, 2)))))
                        sent += 1
            time.sleep(0.001)
        print("sent", sent, flush=True)
        raise SystemExit(0)
    for i in range(count):
        kind = i % 5
        if mode == "flood":
            if kind == 0:    # a sender that does not exist
                s = Candidate(sender=7, k=i % 50, p=0, codec=1, model=0, code=good_u)
            elif kind == 1:  # a step from the far future
                s = Candidate(sender=1, k=10**6, p=1, codec=1, model=0, code=good_u)
            elif kind == 2:  # garbage bytes
                s = Candidate(sender=1, k=i % 50, p=i % 3, codec=1, model=0, code=rng.bytes(int(rng.integers(0, 400))))
            elif kind == 3:  # another codec
                s = Candidate(sender=0, k=i % 50, p=i % 3, codec=6, model=99, code=bytes(20))
            else:            # an impossible input for robot 0, which the simulator would apply
                w["input"].write(Input(robot=0, k=i % 50, v=40.0, omega=9.0, cost=0.0))
                continue
            w["candidate"].write(s)
    for x in w.values():
        x.wait_for_acks(int(5e9))
    print("sent", count, flush=True)
""")


#: the run beside the stranger: realtime-wait makes it last ≥ T of wall time however fast or loaded the host
#: (lockstep, 200 s took 5 s of wall time and could end before a loaded host had the stranger on the domain)
STRANGER_RUN_S = 60.0


def dds_run_with_a_stranger(tmp_path, mode: str, count: int):
    out = tmp_path / "run"
    proc = start_dds_run(out, f"duration_s={STRANGER_RUN_S:g}", "pacing=realtime-wait")
    try:
        domain, run_id = launched_run(proc.pid, 60.0)
        assert wait_progress(domain, run_id, steps=4, timeout_s=60.0) >= 4
        stranger = subprocess.run([sys.executable, "-c", STRANGER, str(domain), run_id, mode, str(count)],
                                  capture_output=True, text=True, timeout=300)
        assert stranger.returncode == 0, stranger.stderr
        text, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, text, out


def test_a_flood_of_bad_samples_from_a_stranger_leaves_the_result_unchanged(tmp_path):
    ref = run_inproc(validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"},
                                                    duration_s=STRANGER_RUN_S)))
    code, text, out = dds_run_with_a_stranger(tmp_path, "flood", 10_000)
    assert code == 0, text
    sm = json.loads((out / "summary.json").read_text())
    traj = pd.read_parquet(out / "trajectory.parquet")
    assert np.array_equal(traj[["x", "y", "theta"]].to_numpy(), ref.trajectory_frame()[["x", "y", "theta"]].to_numpy())
    assert sm["complete"] and sm["final_cost"] == ref.summary()["final_cost"]
    rejected = sm["integrity"]["rejected"]
    # every kind was refused somewhere (samples of steps already done never reach a gate: late)
    assert {"unknown_sender", "implausible_step", "out_of_bounds"} <= set(rejected)
    assert sm["integrity"]["conflicts"] == 0
    # the recorder keeps the stranger's samples apart from the run's
    rec = sm["recorder"]
    # (what the stranger sent after the run's STOP is not recorded: how much of the 10,000 lands before
    # it is a race between the flood and the run, so only the bounds are certain)
    foreign = pd.read_parquet(out / "samples_foreign_candidate.parquet")
    foreign_inputs = pd.read_parquet(out / "samples_foreign_input.parquet")
    assert rec["complete_capture"] and 0 < rec["foreign_samples"] == len(foreign) + len(foreign_inputs) <= 10_000
    assert foreign["writer"].nunique() == foreign_inputs["writer"].nunique() == 1  # the stranger's two writers
    assert (foreign_inputs["v"] == 40.0).all()  # every forged input, and only those
    own = pd.read_parquet(out / "samples_candidate.parquet")
    assert len(own) == sum(a["published"]["candidate"] for a in sm["agents"])


def test_a_forged_candidate_that_passes_every_check_is_noticed_not_trusted(tmp_path):
    """Without DDS Security a stranger can claim to be robot 1; what it cannot hide is that robot 1 now
    has two different candidates for the same (k, p). The run says so and is not complete."""
    code, text, out = dds_run_with_a_stranger(tmp_path, "forge", 300)
    sm = json.loads((out / "summary.json").read_text())
    assert code == 1 and not sm["complete"], text
    assert sm["integrity"]["conflicts"] > 0 and "conflict with ones already received" in sm["error"]
    assert sm["recorder"]["foreign_samples"] > 0
