"""The co-simulation master: it refuses FMUs that do not fit, survives FMUs that fail.

Refusals are FmuMismatchError (a ConfigError: ``dmpc`` exits 2) with one message
naming every problem. A failing doStep stops the run with FmuCallError (a
PlantError): the engine keeps the steps recorded so far and marks the run
incomplete. The failing FMUs are built here from deliberately broken Modelica.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from cosim.config import ConfigError, validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.plants import PlantError, make_plant
from cosim.plants.fmu import FmuCallError, FmuMismatchError, FmuPlant
from cosim.plants.settings import FmuPlantSettings
from cosim.rundir import write_run
from fmus.builder import build_all, build_model, fmu_path
from tests.conftest import ROOT

pytestmark = pytest.mark.fmu

Z0 = np.array([[0.0, 0.0, 0.0], [1.0, -1.0, 0.5]])

# x(t) of the unicycle plus a state e = 1/(t_fail - t) that leaves to infinity at t_fail
ESCAPE_MO = """within ;
model Escape "unicycle with a state that escapes to infinity at t = t_fail"
  parameter Real t_fail = 5.1 "time of the finite escape";
  parameter Real x0 = 0;
  parameter Real y0 = 0;
  parameter Real theta0 = 0;
  input Real v_d(start = 0);
  input Real omega_d(start = 0);
  output Real x(start = x0, fixed = true);
  output Real y(start = y0, fixed = true);
  output Real theta(start = theta0, fixed = true);
  Real e(start = 1 / t_fail, fixed = true);
equation
  der(x) = v_d * cos(theta);
  der(y) = v_d * sin(theta);
  der(theta) = omega_d;
  der(e) = e ^ 2;
end Escape;
"""


@pytest.fixture(scope="module")
def built():
    return build_all()


@pytest.fixture(scope="module")
def escape(tmp_path_factory):
    """The broken plant, FMI 2.0 and 3.0: {2: path, 3: path}."""
    d = tmp_path_factory.mktemp("escape")
    (d / "Escape.mo").write_text(ESCAPE_MO)
    paths = build_model("Escape", d / "Escape.mo", build_dir=d / "build")
    return {2: paths[0], 3: paths[1]}


def unicycle(**changes) -> FmuPlantSettings:
    return FmuPlantSettings(fmu=str(fmu_path("Unicycle", 2)), **changes)


def paper_doc(plant: dict, **changes) -> dict:
    doc = yaml.safe_load((ROOT / "configs" / "scenarios" / "paper_example_n2.yaml").read_text())
    doc.update(plant=plant, **changes)
    return doc


# -- refusals ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("changes, fragments", [
    ({"inputs": {"v": "vd", "omega": "omega_d"}},
     ["plant.inputs.v: no variable 'vd'", "its inputs: v_d, omega_d"]),
    ({"outputs": {"x": "x0", "y": "y", "theta": "theta"}},
     ["plant.outputs.x: 'x0' is a parameter, not an output"]),
    ({"inputs": {"v": "x", "omega": "omega_d"}}, ["plant.inputs.v: 'x' is a output, not an input"]),
    ({"initial_pose": {"x": "x", "y": "y0", "theta": "theta0"}},
     ["plant.initial_pose.x: 'x' is a output, not a parameter"]),
    ({"initial_pose": {"x": "time", "y": "y0", "theta": "theta0"}},
     ["plant.initial_pose.x: 'time' is a independent, not a parameter"]),
    ({"parameters": {"Kp": 0.1}}, ["plant.parameters.Kp: no variable 'Kp'"]),
    ({"parameters": {"solver.max_steps": 2.5}}, ["plant.parameters.solver.max_steps: 2.5 does not fit its type Integer"]),
    ({"parameters": {"x0": 1.0}}, ["plant.parameters.x0: already set by plant.initial_pose"]),
    ({"outputs": {"x": "x", "y": "x", "theta": "theta"}}, ["plant.outputs: variable 'x' is mapped more than once"]),
])
def test_mapping_errors_are_refused_naming_the_field(built, changes, fragments):
    with pytest.raises(FmuMismatchError) as err:
        FmuPlant(unicycle(**changes), Z0, 0.25)
    msg = str(err.value)
    assert msg.startswith("plant: FMU ") and "does not fit the plant interface" in msg
    for f in fragments:
        assert f in msg
    assert isinstance(err.value, ConfigError) and isinstance(err.value, ValueError)


def test_several_problems_come_in_one_message(built):
    s = unicycle(inputs={"v": "vd", "omega": "w"}, parameters={"d1": 1.0})
    with pytest.raises(FmuMismatchError) as err:
        FmuPlant(s, Z0, 0.25)
    msg = str(err.value)
    assert msg.count("; ") == 2 and "'vd'" in msg and "'w'" in msg and "plant.parameters.d1" in msg


def test_a_calculated_parameter_is_not_a_parameter(built):
    s = FmuPlantSettings(fmu=str(fmu_path("DiffDriveRobot", 3)), parameters={"d1": 1.0})
    with pytest.raises(FmuMismatchError, match="'d1' is a calculatedParameter, not a parameter"):
        FmuPlant(s, Z0, 0.25)


def _rewrite(src: Path, dst: Path, edit_xml=None, keep=lambda name: True) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if not keep(item.filename):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and edit_xml:
                data = edit_xml(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def test_missing_unreadable_model_exchange_and_binaryless_fmus_are_refused(built, tmp_path):
    with pytest.raises(FmuMismatchError, match=r"plant\.fmu: 'nowhere/x\.fmu' not found.*make fmus"):
        FmuPlant(FmuPlantSettings(fmu="nowhere/x.fmu"), Z0, 0.25)
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip")
    with pytest.raises(FmuMismatchError, match="is not a readable FMU"):
        FmuPlant(FmuPlantSettings(fmu=str(junk)), Z0, 0.25)
    src = fmu_path("Unicycle", 2)
    me = _rewrite(src, tmp_path / "me.fmu", lambda x: x.replace("<CoSimulation ", "<ModelExchange "))
    with pytest.raises(FmuMismatchError, match=r"no Co-Simulation interface \(Model Exchange only\)"):
        FmuPlant(FmuPlantSettings(fmu=str(me)), Z0, 0.25)
    bare = _rewrite(src, tmp_path / "bare.fmu", keep=lambda n: not n.startswith("binaries/"))
    with pytest.raises(FmuMismatchError, match=r"no binary for this platform \(binaries/linux64/Unicycle\.so"):
        FmuPlant(FmuPlantSettings(fmu=str(bare)), Z0, 0.25)


def test_make_plant_refuses_before_the_run_and_the_cli_exits_2(built, tmp_path):
    s = validate_scenario(paper_doc({"fmu": str(fmu_path("Unicycle", 2)), "inputs": {"v": "vd", "omega": "omega_d"}}))
    with pytest.raises(FmuMismatchError):
        make_plant(s.plant, Z0, 0.25)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(paper_doc({"fmu": str(fmu_path("Unicycle", 2))})))
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(cfg), "--out", str(tmp_path / "r"),
                           "--quiet", "--set", "plant.outputs.theta=theta0"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "plant.outputs.theta: 'theta0' is a parameter, not an output" in proc.stderr
    assert not (tmp_path / "r").exists()


def test_fmu_check_prints_the_variables_and_the_verdict(built, tmp_path):
    def check(*args):
        return subprocess.run([sys.executable, "-m", "cosim.cli", "fmu", "check", *args],
                              capture_output=True, text=True)

    ok = check(str(fmu_path("DiffDriveRobot", 3)))
    assert ok.returncode == 0, ok.stderr
    for name in ("v_d", "omega_d", "theta0", "solver.rtol", "pi_l.M", "calculatedParameter"):
        assert name in ok.stdout
    assert "FMI 3.0" in ok.stdout and "fits the plant interface" in ok.stdout
    me = _rewrite(fmu_path("Unicycle", 2), tmp_path / "me.fmu", lambda x: x.replace("<CoSimulation ", "<ModelExchange "))
    bad = check(str(me))
    assert bad.returncode == 1 and "does not fit the plant interface" in bad.stdout and "Model Exchange" in bad.stdout
    missing = check(str(tmp_path / "none.fmu"))
    assert missing.returncode == 2 and "not found" in missing.stderr


# -- running ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmi", [2, 3])
def test_a_failing_do_step_ends_the_run_incomplete_with_the_data_so_far(escape, tmp_path, fmi):
    s = validate_scenario(paper_doc({"fmu": str(escape[fmi])}, duration_s=10))
    rec = run_inproc(s)
    assert not rec.complete
    # e escapes at t = 5.1 s: steps 0..19 end by 5.0 s, step 20 ([5.0, 5.25]) fails
    assert rec.steps_done == 20
    assert f"fmi{fmi}DoStep returned Error (3) for robot0 at t=5 s" in rec.error
    assert "step size underflow" in rec.error  # the FMU's own message, passed through
    assert np.isfinite(rec.poses[:21]).all() and np.isnan(rec.poses[21:]).all()
    assert np.isfinite(rec.inputs[:20]).all()
    out = write_run(rec, tmp_path / "run")
    sm = json.loads((out / "summary.json").read_text())
    assert sm["complete"] is False and sm["steps"] == 20 and "DoStep" in sm["error"]


def test_a_parameter_that_makes_the_model_fail_is_reported(escape):
    """``parameters`` reach the FMU: an earlier escape time fails an earlier step."""
    s = validate_scenario(paper_doc({"fmu": str(escape[2]), "parameters": {"t_fail": 1.1}}, duration_s=10))
    rec = run_inproc(s)
    assert rec.steps_done == 4 and "at t=1 s" in rec.error


def test_a_failing_do_step_through_the_cli_exits_1_and_writes_the_run(escape, tmp_path):
    cfg = tmp_path / "escape.yaml"
    cfg.write_text(yaml.safe_dump(paper_doc({"fmu": str(escape[3])}, duration_s=10)))
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(cfg), "--out", str(out), "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    sm = json.loads((out / "summary.json").read_text())
    assert sm["complete"] is False and sm["steps"] == 20


def test_solver_bound_and_invalid_tolerance_fail_as_plant_errors(built):
    with FmuPlant(FmuPlantSettings(fmu=str(fmu_path("DiffDriveRobot", 2)), parameters={"solver.max_steps": 3}),
                  Z0, 0.25) as plant:
        plant.reset()
        with pytest.raises(FmuCallError, match="more than solver.max_steps=3 steps") as err:
            plant.step(0, np.full((2, 2), 0.3))
        assert isinstance(err.value, PlantError) and err.value.status == 3 and err.value.function == "fmi2DoStep"
    with FmuPlant(unicycle(parameters={"solver.rtol": 2.0}), Z0, 0.25) as plant:
        with pytest.raises(FmuCallError, match=r"solver\.rtol must lie in \(0, 1\), got 2"):
            plant.reset()


@pytest.mark.parametrize("fmi", [2, 3])
def test_parameters_reset_and_close(built, fmi):
    path = str(fmu_path("DiffDriveRobot", fmi))
    u = np.array([[0.3, 0.2], [-0.2, 0.1]])
    with FmuPlant(FmuPlantSettings(fmu=path), Z0, 0.25) as plant:
        z0 = plant.reset()
        np.testing.assert_array_equal(z0, Z0)
        first = [plant.step(k, u) for k in range(8)]
        np.testing.assert_array_equal(plant.reset(), Z0)  # re-initialised, wheels at rest again
        again = [plant.step(k, u) for k in range(8)]
        np.testing.assert_array_equal(first, again)
        unzipped = plant._unzipped
    assert not unzipped.exists()
    plant.close()  # twice is fine
    errors = {}
    for gains in ({}, {"Kp": 0.005, "Ki": 0.05}):
        with FmuPlant(FmuPlantSettings(fmu=path, parameters=gains), Z0, 0.25) as plant:
            plant.reset()
            assert plant.values("pi_l.Kp").tolist() == [gains.get("Kp", 0.05)] * 2
            for k in range(4):
                plant.step(k, u)
            errors[bool(gains)] = np.abs(plant.values("pi_l.e"))
    # after 1 s the default wheel loops (slowest pole -15/s) have settled, ten times softer ones not
    assert np.all(errors[False] < 1e-4) and np.all(errors[True] > 0.1)


def test_an_fmu_whose_binary_refuses_to_instantiate_is_an_invalid_input(built, tmp_path):
    """The binary checks the GUID / instantiationToken: a mismatching description is refused."""
    for fmi in (2, 3):
        src = fmu_path("Unicycle", fmi)
        key = "guid" if fmi == 2 else "instantiationToken"
        edited = _rewrite(src, tmp_path / f"edited{fmi}.fmu",
                          lambda x, key=key: x.replace(f'{key}="{{', f'{key}="{{0'))
        with pytest.raises(FmuMismatchError, match=r"cannot be instantiated: fmi[23]Instantiate"):
            FmuPlant(FmuPlantSettings(fmu=str(edited)), Z0, 0.25)
