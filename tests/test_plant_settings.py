"""The scenario's plant section: YAML shape of an FMU plant, the union, paths, the default plant."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from cosim.config import ConfigError, Scenario, dump_scenario, load_scenario, validate_scenario
from cosim.plants.settings import DEFAULT_FMU, ExactPlantSettings, FmuPlantSettings
from fmus import build_dir
from tests.conftest import SCENARIOS

ISSUE_YAML = """
plant:
  fmu: DiffDriveRobot.fmu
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
    assert s.plant.fmu == str(build_dir() / "DiffDriveRobot.fmu")  # a shipped plant's build
    assert (s.plant.inputs.v, s.plant.inputs.omega) == ("v_d", "omega_d")
    assert (s.plant.outputs.x, s.plant.outputs.y, s.plant.outputs.theta) == ("x", "y", "theta")
    assert (s.plant.initial_pose.x, s.plant.initial_pose.theta) == ("x0", "theta0")
    assert s.plant.parameters == {}


def test_fmu_is_the_only_required_key_and_mapping_defaults_are_the_shipped_names():
    s = validate_scenario(paper_doc(plant={"fmu": "x.fmu"}))
    assert s.plant == FmuPlantSettings(fmu=str(Path("x.fmu").absolute()), inputs={"v": "v_d", "omega": "omega_d"},
                                       outputs={"x": "x", "y": "y", "theta": "theta"},
                                       initial_pose={"x": "x0", "y": "y0", "theta": "theta0"})


def test_exact_plant_is_chosen_by_its_model_key():
    s = validate_scenario(paper_doc(plant={"model": "exact_unicycle"}))
    assert isinstance(s.plant, ExactPlantSettings)


def test_default_plant_is_the_kinematic_fmu():
    s = validate_scenario(paper_doc())
    assert isinstance(s.plant, FmuPlantSettings) and s.plant.fmu == str(build_dir() / DEFAULT_FMU)
    assert Scenario.model_fields["plant"].default.fmu == "Unicycle.fmu"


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
    s = load_scenario(path, ["plant={fmu: fmi3/Unicycle.fmu, parameters: {solver.rtol: 1.0e-10}}"])
    assert isinstance(s.plant, FmuPlantSettings) and s.plant.parameters == {"solver.rtol": 1e-10}
    assert s.plant.fmu == str(build_dir() / "fmi3" / "Unicycle.fmu")


def test_one_mapped_name_can_be_changed_alone():
    s = FmuPlantSettings(fmu="a.fmu", outputs={"theta": "heading"}, initial_pose={"y": "start_y"})
    assert (s.outputs.x, s.outputs.theta) == ("x", "heading")
    assert (s.initial_pose.x, s.initial_pose.y) == ("x0", "start_y")


def test_parameter_values_keep_their_yaml_type():
    p = FmuPlantSettings(fmu="a.fmu", parameters={"n": 3, "k": 0.5, "on": True}).parameters
    assert type(p["n"]) is int and type(p["k"]) is float and type(p["on"]) is bool


def test_paths_resolve_once_shipped_builds_to_the_build_directory_others_to_the_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    plant = lambda fmu: validate_scenario(paper_doc(plant={"fmu": fmu})).plant.fmu  # noqa: E731
    assert plant("no/such/plant.fmu") == str(tmp_path / "no" / "such" / "plant.fmu")
    assert plant(str(tmp_path / "abs.fmu")) == str(tmp_path / "abs.fmu")
    assert plant("fmi3/DiffDriveRobot.fmu") == str(build_dir() / "fmi3" / "DiffDriveRobot.fmu")
    # a plant of one's own with a shipped plant's name is still reachable as a path
    assert plant("./Unicycle.fmu") == str(tmp_path / "Unicycle.fmu")
    monkeypatch.setenv("DMPC_FMU_DIR", str(tmp_path / "fmus"))
    assert plant("Unicycle.fmu") == str(tmp_path / "fmus" / "Unicycle.fmu")
    # resolving is idempotent: the resolved scenario (a run's config.yaml) means the same again
    s = validate_scenario(paper_doc(plant={"fmu": "Unicycle.fmu"}))
    assert validate_scenario(yaml.safe_load(dump_scenario(s))) == s