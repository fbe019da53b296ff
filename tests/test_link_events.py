"""Conditions per link and over time (issue 9, item 5): an outage of robot 2's links from 50 s to 60 s
shows in its received fraction and in the cost, and the formation recovers afterwards, on both engines.

The reference is the same run without the outage (same seed): before 50 s the two are identical,
bit for bit; during the window robot 2 hears nobody and nobody hears it; afterwards the formation
converges as the undisturbed one does.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim.config import validate_scenario
from cosim.engines.dds import run_dds
from cosim.engines.inproc import run_inproc
from cosim.tasks import random_task

DT, START, END = 0.25, 50.0, 60.0


def scenario(outage: bool, engine: str = "inproc"):
    doc = random_task(3, 3, extent=8.0, duration_s=150.0)
    net = {"name": "outage" if outage else "calm", "topics": ["candidate"], "delay_ms": 1.0}
    if outage:
        net["events"] = [{"start_s": START, "end_s": END, "robot": 2, "outage": True}]
    doc.update(plant={"model": "exact_unicycle"}, policy={"name": "no-wait"}, network=net, engine=engine)
    return validate_scenario(doc)


def check(ref, rec):
    n_window = int(round((END - START) / DT))
    k0 = int(START / DT)
    iterations = rec.scenario.controller.iterations
    assert rec.complete, rec.error
    # before the window nothing differs
    assert np.array_equal(rec.poses[: k0 + 1], ref.poses[: k0 + 1])
    # during it robot 2 missed both peers' messages, the others robot 2's: every iteration of 40 steps
    miss = [a["missing"] - b["missing"] for a, b in zip(rec.summary()["agents"], ref.summary()["agents"])]
    assert miss[2] == pytest.approx(2 * iterations * n_window, rel=0.05)
    assert miss[0] == pytest.approx(iterations * n_window, rel=0.05) and miss[1] == pytest.approx(miss[0], rel=0.05)
    sm = rec.summary()
    assert sm["agents"][2]["received_fraction"] < min(a["received_fraction"] for a in sm["agents"][:2])
    # the cost felt it: robot 2 drove on alone, on an open-loop guess of its peers
    window = slice(k0, k0 + n_window + 20)
    assert np.max(np.abs(rec.costs[window, 0] - ref.costs[window, 0]) / ref.costs[window, 0]) > 1e-3
    # ... and the formation recovered
    assert sm["final_cost"] <= 1e-10 and max(sm["final_position_error_m"]) <= 1e-3
    assert sm["network"]["nodes"]["agent2"]["candidate"]["outage"] == 2 * iterations * n_window
    return sm


def test_an_outage_of_one_robot_shows_and_the_formation_recovers_inproc():
    check(run_inproc(scenario(False)), run_inproc(scenario(True)))


@pytest.mark.dds
@pytest.mark.slow
def test_an_outage_of_one_robot_shows_and_the_formation_recovers_dds():
    ref = run_inproc(scenario(False))
    rec = run_dds(scenario(True, "dds"))
    sm = check(ref, rec)
    assert sm["dds"]["relayed"]
