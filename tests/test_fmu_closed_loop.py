"""Closed loops on the plant FMUs: the paper example (kinematic) and parallel parking (multibody)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from cosim.config import load_scenario, validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.plants.settings import FmuPlantSettings
from fmus.builder import build_all
from tests.conftest import ROOT

pytestmark = pytest.mark.fmu

SCENARIOS = ROOT / "configs" / "scenarios"


@pytest.fixture(scope="module")
def built():
    return build_all()


@pytest.fixture(scope="module")
def paper_runs(built):
    """The paper example as shipped (default plant: the kinematic FMU, FMI 2.0) and on FMI 3.0."""
    shipped = load_scenario(SCENARIOS / "paper_example_n2.yaml")
    doc = yaml.safe_load((SCENARIOS / "paper_example_n2.yaml").read_text())
    fmi3 = validate_scenario({**doc, "plant": {"fmu": "fmi3/Unicycle.fmu"}})
    return shipped, run_inproc(shipped), run_inproc(fmi3)


def test_paper_example_on_the_kinematic_fmu_reaches_the_cost_floor(paper_runs):
    shipped, rec2, rec3 = paper_runs
    assert isinstance(shipped.plant, FmuPlantSettings) and shipped.plant.fmu.endswith("Unicycle.fmu")
    for rec in (rec2, rec3):
        sm = rec.summary()
        assert sm["complete"] and sm["steps"] == 800
        assert sm["final_cost"] <= 1e-14


def test_fmi_2_and_3_builds_give_identical_closed_loops(paper_runs):
    _, rec2, rec3 = paper_runs
    np.testing.assert_array_equal(rec2.poses, rec3.poses)  # one C core behind both interfaces


@pytest.mark.slow
def test_parallel_parking_with_six_robots_on_the_multibody_fmu_converges(built):
    s = load_scenario(SCENARIOS / "parallel_parking_6.yaml")
    assert s.n == 6 and s.duration_s == 600 and s.plant.fmu.endswith("DiffDriveRobot.fmu")
    rec = run_inproc(s)
    sm = rec.summary()
    assert sm["complete"], sm["error"]
    assert max(sm["final_position_error_m"]) <= 1e-3
    # the formation really moved: every robot ends about 1 m from where it started (sideways)
    moved = np.hypot(*(rec.poses[-1, :, :2] - rec.poses[0, :, :2]).T)
    np.testing.assert_allclose(moved, 1.0, atol=2e-3)
