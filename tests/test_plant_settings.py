"""The scenario's plant section: YAML shape of an FMU plant, the union, paths, the default plant."""

from __future__ import annotations

import os

import pytest
import yaml

from cosim.config import PROJECT_ROOT, ConfigError, Scenario, load_scenario, validate_scenario
from cosim.plants.settings import DEFAULT_FMU, ExactPlantSettings, FmuPlantSettings

SCENARIOS = PROJECT_ROOT / "configs" / "scenarios"

ISSUE_YAML = """
plant:
  fmu: fmus/build/DiffDriveRobot.fmu
  inputs: {v: v_d, omega: omega_d}            # FMU variable names
  outputs: {x: x, y: y, theta: theta}
  initial_pose: {x: x0, y: y0, theta: theta0}  # parameters set before initialisation
  parameters: {}                               # further start values by name
"""


def paper_doc(**changes) -> dict:
    doc = yaml.safe_load((SCENARIOS / "paper_example_n2.yaml").read_text())
    doc.update(changes)
    return doc


def test_the_issue_yaml_shape_validates():
    plant = yaml.safe_load(ISSUE_YAML)["plant"]
    s = validate_scenario(paper_doc(plant=plant))
    assert isinstance(s.plant, FmuPlantSettings)
    assert s.plant.fmu == "fmus/build/DiffDriveRobot.fmu"
    assert (s.plant.inputs.v, s.plant.inputs.omega) == ("v_d", "omega_d")
    assert (s.plant.outputs.x, s.plant.outputs.y, s.plant.outputs.theta) == ("x", "y", "theta")
    assert (s.plant.initial_pose.x, s.plant.initial_pose.theta) == ("x0", "theta0")
    assert s.plant.parameters == {}


def test_fmu_is_the_only_required_key_and_mapping_defaults_are_the_shipped_names():
    s = validate_scenario(paper_doc(plant={"fmu": "x.fmu"}))
    assert s.plant == FmuPlantSettings(fmu="x.fmu", inputs={"v": "v_d", "omega": "omega_d"},
                                       outputs={"x": "x", "y": "y", "theta": "theta"},
                                       initial_pose={"x": "x0", "y": "y0", "theta": "theta0"})


def test_exact_plant_is_chosen_by_its_model_key():
    s = validate_scenario(paper_doc(plant={"model": "exact_unicycle"}))
    assert isinstance(s.plant, ExactPlantSettings)


def test_default_plant_is_the_kinematic_fmu():
    s = validate_scenario(paper_doc())
    assert isinstance(s.plant, FmuPlantSettings) and s.plant.fmu == DEFAULT_FMU
    assert Scenario.model_fields["plant"].default.fmu == "fmus/build/Unicycle.fmu"


@pytest.mark.parametrize("plant, fragment", [
    ({"fmu": "a.fmu", "inputs": {"v": "v_d", "omega": "omega_d", "extra": "z"}}, "plant.fmu.inputs.extra"),
    ({"fmu": "a.fmu", "outputs": {"x": "x", "y": ""}}, "plant.fmu.outputs.y"),
    ({"fmu": "a.fmu", "model": "exact_unicycle"}, "plant.fmu.model"),
    ({"fmu": "plant.zip"}, "must name a .fmu file"),
    ({"fmu": "a.fmu", "parameters": {"Kp": "big"}}, "plant.fmu.parameters.Kp"),
    ({"model": "other"}, "plant.exact_unicycle.model"),
])
def test_invalid_plant_sections_name_the_field(plant, fragment):
    with pytest.raises(ConfigError, match=fragment.replace(".", r"\.")):
        validate_scenario(paper_doc(plant=plant))


def test_fmu_errors_do_not_mention_the_other_plant_kind():
    with pytest.raises(ConfigError) as err:
        validate_scenario(paper_doc(plant={"fmu": "a.fmu", "inputs": {"v": 3}}))
    assert "exact_unicycle" not in str(err.value)


def test_override_switches_the_plant_from_the_command_line(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(paper_doc(plant={"model": "exact_unicycle"})))
    s = load_scenario(path, ["plant={fmu: fmus/build/fmi3/Unicycle.fmu, parameters: {solver.rtol: 1.0e-10}}"])
    assert isinstance(s.plant, FmuPlantSettings) and s.plant.parameters == {"solver.rtol": 1e-10}


def test_one_mapped_name_can_be_changed_alone():
    s = FmuPlantSettings(fmu="a.fmu", outputs={"theta": "heading"}, initial_pose={"y": "start_y"})
    assert (s.outputs.x, s.outputs.theta) == ("x", "heading")
    assert (s.initial_pose.x, s.initial_pose.y) == ("x0", "start_y")


def test_parameter_values_keep_their_yaml_type():
    p = FmuPlantSettings(fmu="a.fmu", parameters={"n": 3, "k": 0.5, "on": True}).parameters
    assert type(p["n"]) is int and type(p["k"]) is float and type(p["on"]) is bool


def test_relative_paths_resolve_against_cwd_first_then_the_project_root(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    nowhere = FmuPlantSettings(fmu="no/such/plant.fmu")  # stays as given: the error names it
    assert str(nowhere.path()) == "no/such/plant.fmu"
    # a file present only below the project root is found there (fmus/build is git-ignored)
    probe = PROJECT_ROOT / "fmus" / "build" / "probe-settings-test.fmu"
    probe.parent.mkdir(parents=True, exist_ok=True)
    probe.write_bytes(b"")
    try:
        s = FmuPlantSettings(fmu="fmus/build/probe-settings-test.fmu")
        assert s.path() == probe
        # ... unless the working directory has it
        (tmp_path / "fmus" / "build").mkdir(parents=True)
        (tmp_path / "fmus" / "build" / "probe-settings-test.fmu").write_bytes(b"")
        assert s.path().resolve() == (tmp_path / "fmus" / "build" / "probe-settings-test.fmu").resolve()
    finally:
        probe.unlink()
    absolute = FmuPlantSettings(fmu=os.fspath(tmp_path / "abs.fmu"))
    assert absolute.path() == tmp_path / "abs.fmu"
