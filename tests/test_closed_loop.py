"""Closed loop on the in-process engine against the issue's convergence standards."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from cosim.config import validate_scenario
from cosim.engines import inproc
from cosim.outputs import MANIFEST
from cosim.plants import PlantError
from cosim.rundir import FILES
from cosim.runner import run_scenario
from cosim.summary import time_below
from cosim.tasks import random_task

SUMMARY_KEYS = {
    "final_cost", "final_cost_per_agent", "final_position_error_m", "final_heading_error_rad",
    "time_to_cost_below", "steps", "sim_time_s", "wall_time_s", "messages_sent",
    "messages_received", "received_fraction", "payload_bytes_per_message", "complete",
}


def test_paper_example_full_communication(paper_exact, tmp_path):
    rec, out = run_scenario(paper_exact, tmp_path / "run", progress=False)
    sm = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= sm.keys()
    assert sm["complete"] and sm["steps"] == 800 and sm["sim_time_s"] == 200.0
    assert sm["final_cost"] <= 1e-15
    assert max(sm["final_position_error_m"]) <= 1e-4
    assert sm["time_to_cost_below"]["1e-08"] <= 40.0
    assert sm["received_fraction"] == 1.0 and sm["messages_sent"] == 2 * 800 * 3
    assert sm["payload_bytes_per_message"] == 320  # 40 float64
    # the run directory is whole, and its tables are what the summary says
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES + (MANIFEST,))
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no partial directory left
    traj = pd.read_parquet(out / "trajectory.parquet")
    cost = pd.read_parquet(out / "cost.parquet")
    assert len(traj) == 801 * 2 and len(cost) == 800 * 2
    last = traj[traj.step == 800].sort_values("robot")
    np.testing.assert_allclose(last[["x", "y", "theta"]].to_numpy(), rec.poses[800])
    assert cost[(cost.step == 799) & (cost.agent == 0)].cost.item() == sm["final_cost"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_random_tasks_converge(seed):
    n = 2 + seed % 3
    doc = random_task(seed, n)
    doc["plant"] = {"model": "exact_unicycle"}
    sm = inproc.run_inproc(validate_scenario(doc)).summary()
    assert sm["complete"]
    assert sm["final_cost"] <= 1e-14, sm["time_to_cost_below"]


def test_failing_plant_keeps_the_data_and_marks_the_run_incomplete(paper_exact, tmp_path, monkeypatch):
    real = inproc.make_plant

    class Failing:
        def __init__(self, plant):
            self.plant = plant

        def reset(self):
            return self.plant.reset()

        def step(self, k, u):
            if k == 7:
                raise PlantError("doStep failed at step 7")
            return self.plant.step(k, u)

        def close(self):
            pass

    monkeypatch.setattr(inproc, "make_plant", lambda *a: Failing(real(*a)))
    rec, out = run_scenario(paper_exact, tmp_path / "run", progress=False)
    sm = json.loads((out / "summary.json").read_text())
    assert sm["complete"] is False and "step 7" in sm["error"] and sm["steps"] == 7
    assert len(pd.read_parquet(out / "trajectory.parquet")) == 8 * 2


def test_time_below_requires_staying_below():
    c = np.array([1.0, 1e-9, 1.0, 1e-9, 1e-10])
    assert time_below(c, 1e-8, 0.25) == 0.75
    assert time_below(c, 1e-20, 0.25) is None
    assert time_below(np.array([1e-9]), 1e-8, 0.25) == 0.0


def test_max_runtime_stops_an_overrunning_run_incomplete_with_its_steps_kept(paper_exact):
    """Waiting over a 150 ms link, each step takes longer than δt of emulated time: T = 5 s runs for R > T.
    A limit between T and R stops it there; the steps it did equal the unlimited run's."""
    slow = {"policy": {"name": "wait"}, "network": {"delay_ms": 150.0}, "duration_s": 5.0}
    doc = paper_exact.model_dump(mode="json")
    full = inproc.run_inproc(validate_scenario({**doc, **slow}))
    assert full.complete and full.emulated_runtime_s > 5.0 * 1.5
    limit = (5.0 + full.emulated_runtime_s) / 2
    rec = inproc.run_inproc(validate_scenario({**doc, **slow, "max_runtime_s": limit}))
    assert not rec.complete and f"max_runtime_s={limit:g} s" in rec.error
    assert 0 < rec.steps_done < full.steps_done and rec.emulated_runtime_s == pytest.approx(limit)
    kk = rec.steps_done
    assert np.array_equal(rec.poses[: kk + 1], full.poses[: kk + 1])
    assert np.array_equal(rec.inputs[:kk], full.inputs[:kk])


def test_max_runtime_below_the_duration_is_refused_naming_the_field(paper_exact):
    from dmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="max_runtime_s=4 s is below duration_s=5 s"):
        validate_scenario({**paper_exact.model_dump(mode="json"), "duration_s": 5.0, "max_runtime_s": 4.0})


def test_a_realtime_factor_paces_only_paced_runs_and_scales_the_runtime_bound(paper_exact):
    from dmpc.errors import ConfigError

    doc = {**paper_exact.model_dump(mode="json"), "duration_s": 8.0}
    with pytest.raises(ConfigError, match="realtime_factor=4 needs pacing: realtime or realtime-wait"):
        validate_scenario({**doc, "realtime_factor": 4.0})
    fast = validate_scenario({**doc, "pacing": "realtime-wait", "realtime_factor": 4.0, "max_runtime_s": 2.0})
    assert fast.tick_s == paper_exact.controller.dt / 4
    with pytest.raises(ConfigError, match=r"below duration_s=8 s / realtime_factor=4 = 2 s"):
        validate_scenario({**doc, "pacing": "realtime", "realtime_factor": 4.0, "max_runtime_s": 1.9})
    # on the emulated clock: a quarter of T, the trajectory of the unpaced run (the agents keep the pace)
    a = inproc.run_inproc(validate_scenario({**doc, "pacing": "realtime-wait"}))
    b = inproc.run_inproc(fast)
    assert b.emulated_runtime_s == pytest.approx(a.emulated_runtime_s / 4, rel=1e-9)
    assert np.array_equal(a.poses, b.poses)


def test_a_dds_run_may_last_until_its_runtime_limit_before_its_processes_give_up(paper_exact):
    """The processes' timeout (3 T + 60 s) once cut the paper-table runs of T = 200 s at 660 s, before
    their limit of 5 T = 1000 s: the row said "timeout" where the run had only been slow."""
    from cosim.engines.roles import run_timeout

    doc = {**paper_exact.model_dump(mode="json"), "duration_s": 200.0}
    assert run_timeout(validate_scenario(doc)) == 3 * 200.0 + 60.0
    for limit in (300.0, 1000.0, 5000.0):
        assert run_timeout(validate_scenario({**doc, "max_runtime_s": limit})) >= limit + 60.0
