"""The robot deployment rehearsed: every agent on a host of its own, DDS over a peer list.

``tests/netns_lab.py`` builds, in a user + network namespace this test creates,
a base station (simulator, recorder) and one network namespace per robot, wired
by veth links into a bridge. Each process gets the peer-list configuration of a
real robot (``--interface eth0 --peer ...``), not loopback. Expectation: the
same trajectory as ``inproc`` to 1e-12, every candidate received, and the DDS
traffic really crossed each robot's link.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.config import dump_scenario, validate_scenario
from cosim.engines.inproc import run_inproc
from tests.conftest import scenario_doc

pytestmark = [pytest.mark.dds, pytest.mark.slow]

LAB = Path(__file__).with_name("netns_lab.py")
UNSHARE = ["unshare", "--map-root-user", "--net"]


def _namespaces_available() -> str:
    """Why a private network cannot be built here ('' if it can)."""
    missing = [t for t in ("unshare", "nsenter", "ip") if shutil.which(t) is None]
    if missing:
        return f"missing {', '.join(missing)}"
    probe = subprocess.run(UNSHARE + ["ip", "link", "add", "b0", "type", "bridge"], capture_output=True, text=True)
    return "" if probe.returncode == 0 else f"no user network namespaces: {probe.stderr.strip()}"


@pytest.mark.skipif(bool(_namespaces_available()), reason=_namespaces_available() or "ok")
def test_agents_on_separate_hosts_reproduce_inproc(tmp_path):
    s = validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}, duration_s=20))
    cfg = tmp_path / "scenario.yaml"
    cfg.write_text(dump_scenario(s))
    out = tmp_path / "run"
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"config": str(cfg), "out": str(out), "robots": s.n, "domain": 7,
                                "run_id": "lab1", "python": sys.executable, "timeout_s": 150}))
    lab = subprocess.run(UNSHARE + [sys.executable, str(LAB), str(spec)], capture_output=True, text=True,
                         timeout=200, cwd=Path(__file__).parents[1])
    assert lab.returncode == 0, lab.stderr[-2000:]
    result = json.loads(lab.stdout.strip().splitlines()[-1])
    assert result["exit_codes"] == {"record": 0, "agent0": 0, "agent1": 0, "sim": 0}, lab.stdout[-2000:]
    sm = json.loads((out / "summary.json").read_text())
    assert sm["complete"] and sm["received_fraction"] == 1.0 and sm["recorder"]["complete_capture"]
    ref = run_inproc(s)
    traj = pd.read_parquet(out / "trajectory.parquet")[["x", "y", "theta"]].to_numpy()
    assert np.max(np.abs(traj - ref.trajectory_frame()[["x", "y", "theta"]].to_numpy())) <= 1e-12
    # every candidate a robot sent or received crossed its link: at least their payloads
    for i, agent in enumerate(sm["agents"]):
        payloads = (agent["sent"] + agent["received"]) * sm["payload_bytes_per_message"]
        assert result["link_bytes"][f"robot{i}"] >= payloads > 0
