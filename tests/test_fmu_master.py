"""The co-simulation master: it refuses FMUs that do not fit, survives FMUs that fail.

Refusals are FmuMismatchError (a ConfigError: ``dmpc`` exits 2) with one message
naming every problem. A failing doStep stops the run with FmuCallError (a
PlantError), a doStep that does not complete its step with FmuStepError: the
engine keeps the steps recorded so far and marks the run incomplete. The failing
FMUs are built here by the project's toolchain, from deliberately broken Modelica
(Escape) or from a plain model with the FMI glue templates edited (Probe).
"""

from __future__ import annotations

import ctypes
import json
import logging
import shutil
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
from cosim.plants.fmi import step_complete
from cosim.plants.fmu import FmuCallError, FmuMismatchError, FmuPlant, FmuStepError
from cosim.plants.settings import FmuPlantSettings
from cosim.rundir import write_run
from fmus import codegen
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


# A unicycle whose doStep misbehaves on request. The model is plain; the misbehaviour is C added
# to copies of the FMI glue templates (fmus/templates/fmi2.c, fmi3.c): the doStep whose step
# [t, t + h] contains stop_time does what stop_kind says, terminate fails when bad_terminate is
# set, and the binary exports counters of live instances and of terminate calls.
PROBE_MO = """within ;
model Probe "unicycle whose doStep misbehaves on request (a test FMU)"
  parameter Real stop_kind = 0 "0 none, 1 terminate, 2 early return, 3 short step, 4 discard, 5 error";
  parameter Real stop_time = 1e9 "the doStep over a step containing this time misbehaves";
  parameter Real bad_terminate = 0 "nonzero: fmiTerminate returns Error";
  parameter Real x0 = 0;
  parameter Real y0 = 0;
  parameter Real theta0 = 0;
  input Real v_d(start = 0);
  input Real omega_d(start = 0);
  output Real x(start = x0, fixed = true);
  output Real y(start = y0, fixed = true);
  output Real theta(start = theta0, fixed = true);
equation
  der(x) = v_d * cos(theta);
  der(y) = v_d * sin(theta);
  der(theta) = omega_d;
end Probe;
"""
TERMINATE, EARLY, SHORT, DISCARD, ERROR = 1, 2, 3, 4, 5

PROBE_COMMON = r"""
/* ---- the probe (tests/test_fmu_master.py) ---- */
__attribute__((visibility("default"))) int probe_live = 0;      /* instances alive */
__attribute__((visibility("default"))) int probe_terminates = 0; /* terminate calls */
static const char *PROBE_WHAT[] = {"", "terminateSimulation", "earlyReturn", "a short step", "Discard", "Error"};

static double probe_param(const Core *c, const char *name) {
    int i;
    for (i = 0; i < NVR; ++i)
        if (VARS[i].kind == K_PARAM && strcmp(VARS[i].name, name) == 0) return c->p[VARS[i].index];
    return 0.0;
}
static int probe_kind(const Core *c, double t, double h) {
    double ts = probe_param(c, "stop_time");
    return (t <= ts && ts < t + h) ? (int)probe_param(c, "stop_kind") : 0;
}
"""

PROBE_EDITS = {  # (text of the template, replacement): each text occurs exactly once
    2: [('#include "fmu_core.h"\n', '#include "fmu_core.h"\n' + PROBE_COMMON),
        ("    inst->core.owner = inst;\n", "    inst->core.owner = inst;\n    ++probe_live;\n"),
        ("void fmi2FreeInstance(fmi2Component c) {\n    if (!c) return;\n",
         "void fmi2FreeInstance(fmi2Component c) {\n    if (!c) return;\n    --probe_live;\n"),
        ("fmi2Status fmi2DoStep(fmi2Component c,", "static fmi2Status inner_fmi2DoStep(fmi2Component c,"),
        ("fmi2Status fmi2Terminate(fmi2Component c) {", "static fmi2Status inner_fmi2Terminate(fmi2Component c) {"),
        ("fmi2Status fmi2GetBooleanStatus(fmi2Component c,", "static fmi2Status inner_fmi2GetBooleanStatus(fmi2Component c,")],
    3: [('#include "fmu_core.h"\n', '#include "fmu_core.h"\n' + PROBE_COMMON),
        ("    inst->core.owner = inst;\n", "    inst->core.owner = inst;\n    ++probe_live;\n"),
        ("void fmi3FreeInstance(fmi3Instance instance) { free(instance); }",
         "void fmi3FreeInstance(fmi3Instance instance) { if (instance) --probe_live; free(instance); }"),
        ("fmi3Status fmi3DoStep(fmi3Instance instance,", "static fmi3Status inner_fmi3DoStep(fmi3Instance instance,"),
        ("fmi3Status fmi3Terminate(fmi3Instance instance) {", "static fmi3Status inner_fmi3Terminate(fmi3Instance instance) {")],
}

PROBE_WRAPPERS = {
    2: r"""
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    int kind;
    fmi2Status st;
    CHECK_INSTANCE(fmi2DoStep);
    kind = probe_kind(&INST->core, t, h);
    if (kind == 0) return inner_fmi2DoStep(c, t, h, noSet);
    if (kind == 5) {
        core_log(&INST->core, CORE_ERROR, "logStatusError", "probe: Error at t=%g", t);
        INST->core.mode = MODE_FAILED;
        return fmi2Error;
    }
    st = inner_fmi2DoStep(c, t, probe_param(&INST->core, "stop_time") - t, noSet); /* up to stop_time */
    if (st != fmi2OK) return st;
    core_log(&INST->core, CORE_WARNING, "logStatusError", "probe: %s at t=%g", PROBE_WHAT[kind], INST->core.t);
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE(fmi2GetBooleanStatus);
    if (s == fmi2Terminated && (int)probe_param(&INST->core, "stop_kind") == 1) {
        *value = INST->core.t >= probe_param(&INST->core, "stop_time") ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return inner_fmi2GetBooleanStatus(c, s, value);
}
fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE(fmi2Terminate);
    ++probe_terminates;
    if (probe_param(&INST->core, "bad_terminate") != 0.0) {
        core_log(&INST->core, CORE_ERROR, "logStatusError", "probe: terminate refused");
        return fmi2Error;
    }
    return inner_fmi2Terminate(c);
}
""",
    3: r"""
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    int kind;
    fmi3Status st;
    CHECK_INSTANCE();
    kind = probe_kind(&INST->core, t, h);
    if (kind == 5) {
        core_log(&INST->core, CORE_ERROR, "logStatusError", "probe: Error at t=%g", t);
        INST->core.mode = MODE_FAILED;
        return fmi3Error;
    }
    if (kind >= 2) h = probe_param(&INST->core, "stop_time") - t; /* up to stop_time only */
    st = inner_fmi3DoStep(instance, t, h, noSet, eventHandlingNeeded, terminateSimulation, earlyReturn,
                          lastSuccessfulTime);
    if (kind == 0 || st != fmi3OK) return st;
    core_log(&INST->core, CORE_WARNING, "logStatusError", "probe: %s at t=%g", PROBE_WHAT[kind], INST->core.t);
    if (kind == 1) *terminateSimulation = fmi3True;
    if (kind == 2) *earlyReturn = fmi3True;
    return kind == 4 ? fmi3Discard : fmi3OK;
}
fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE();
    ++probe_terminates;
    if (probe_param(&INST->core, "bad_terminate") != 0.0) {
        core_log(&INST->core, CORE_ERROR, "logStatusError", "probe: terminate refused");
        return fmi3Error;
    }
    return inner_fmi3Terminate(instance);
}
""",
}


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """The probe plant, FMI 2.0 and 3.0: {2: path, 3: path}, built and validated like the shipped ones."""
    d = tmp_path_factory.mktemp("probe")
    templates = d / "templates"
    shutil.copytree(codegen.TEMPLATES, templates)
    for fmi, edits in PROBE_EDITS.items():
        glue = templates / f"fmi{fmi}.c"
        text = glue.read_text()
        for old, new in edits:
            assert text.count(old) == 1, f"fmi{fmi}.c changed: {old!r}"
            text = text.replace(old, new)
        glue.write_text(text + PROBE_WRAPPERS[fmi])
    (d / "Probe.mo").write_text(PROBE_MO)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(codegen, "TEMPLATES", templates)  # compile_library takes the glue from here
        paths = build_model("Probe", d / "Probe.mo", build_dir=d / "build")
    return {2: paths[0], 3: paths[1]}


class Counters:
    """The probe binary's counters, read through a handle of our own (it keeps the library loaded)."""

    def __init__(self, plant: FmuPlant):
        import fmpy

        plat = fmpy.platform if plant.r.fmi == 2 else fmpy.platform_tuple
        self.lib = ctypes.CDLL(str(plant._unzipped / "binaries" / plat / f"Probe{fmpy.sharedLibraryExtension}"))

    @property
    def live(self) -> int:
        return ctypes.c_int.in_dll(self.lib, "probe_live").value

    @property
    def terminates(self) -> int:
        return ctypes.c_int.in_dll(self.lib, "probe_terminates").value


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


# -- doSteps that do not complete their step ------------------------------------------------------

def probe_doc(path, **parameters) -> dict:
    return paper_doc({"fmu": str(path), "parameters": {k: float(v) for k, v in parameters.items()}}, duration_s=10)


# stop_time 5.1 lies in step 20, [5.0, 5.25]: what the master must say, written out in full
STOPS = {
    (3, TERMINATE): "fmi3DoStep returned OK (0) for robot0 at t=5 s with terminateSimulation, "
                    "lastSuccessfulTime = 5.25: the FMU ends the simulation; probe: terminateSimulation at t=5.25",
    (3, EARLY): "fmi3DoStep returned OK (0) for robot0 at t=5 s with earlyReturn, lastSuccessfulTime = 5.1: "
                "the FMU stopped at t=5.1 s, before the end of the step at 5.25 s; "
                "the master does not support partial steps; probe: earlyReturn at t=5.1",
    (3, SHORT): "fmi3DoStep returned OK (0) for robot0 at t=5 s with lastSuccessfulTime = 5.1: "
                "the FMU stopped at t=5.1 s, before the end of the step at 5.25 s; "
                "the master does not support partial steps; probe: a short step at t=5.1",
    (3, DISCARD): "fmi3DoStep returned Discard (2) for robot0 at t=5 s with lastSuccessfulTime = 5.1: "
                  "the FMU stopped at t=5.1 s, before the end of the step at 5.25 s; "
                  "the master does not support partial steps; probe: Discard at t=5.1",
    (2, TERMINATE): "fmi2DoStep returned Discard (2) for robot0 at t=5 s with fmi2Terminated, "
                    "fmi2LastSuccessfulTime = 5.1: the FMU ends the simulation; the FMU stopped at t=5.1 s, "
                    "before the end of the step at 5.25 s; the master does not support partial steps; "
                    "probe: terminateSimulation at t=5.1",
    (2, DISCARD): "fmi2DoStep returned Discard (2) for robot0 at t=5 s with fmi2LastSuccessfulTime = 5.1: "
                  "the FMU stopped at t=5.1 s, before the end of the step at 5.25 s; "
                  "the master does not support partial steps; probe: Discard at t=5.1",
}


@pytest.mark.parametrize("fmi, kind", list(STOPS), ids=[f"fmi{f}-{k}" for f, k in STOPS])
def test_a_step_the_fmu_does_not_complete_ends_the_run_with_the_data_so_far(probe, fmi, kind):
    reference = run_inproc(validate_scenario(probe_doc(probe[fmi])))  # the same FMU, behaving
    assert reference.complete and reference.steps_done == 40
    rec = run_inproc(validate_scenario(probe_doc(probe[fmi], stop_kind=kind, stop_time=5.1)))
    assert not rec.complete
    assert rec.error == "FmuStepError: " + STOPS[fmi, kind]
    assert rec.steps_done == 20  # steps 0..19 end by 5.0 s; step 20 is the one cut short
    np.testing.assert_array_equal(rec.poses[:21], reference.poses[:21])
    np.testing.assert_array_equal(rec.inputs[:20], reference.inputs[:20])
    assert np.isnan(rec.poses[21:]).all()


def test_the_step_error_carries_what_the_fmu_reported(probe):
    s = FmuPlantSettings(fmu=str(probe[3]), parameters={"stop_kind": float(EARLY), "stop_time": 0.6})
    with FmuPlant(s, Z0, 0.25) as plant:
        plant.reset()
        plant.step(0, np.zeros((2, 2)))
        with pytest.raises(FmuStepError) as err:
            for k in range(1, 3):
                plant.step(k, np.zeros((2, 2)))
    e = err.value
    assert isinstance(e, FmuCallError) and isinstance(e, PlantError)
    assert (e.function, e.status, e.instance, e.t, e.t_end) == ("fmi3DoStep", 0, "robot0", 0.5, 0.75)
    assert e.last_successful_time == 0.6 and not e.terminate
    assert e.flags == ("earlyReturn", "lastSuccessfulTime = 0.6")


def test_a_step_counts_as_complete_up_to_rounding_of_its_end():
    assert step_complete(5.25, 5.25) and step_complete(5.3, 5.25)
    assert step_complete(np.nextafter(5.25, 0.0), 5.25)  # an FMU that accumulates its time
    assert step_complete(5.25 - 4e-9, 5.25) and not step_complete(5.25 - 6e-9, 5.25)
    assert not step_complete(5.1, 5.25)
    assert step_complete(1e6 - 1e-4, 1e6) and not step_complete(1e6 - 1e-2, 1e6)  # relative beyond 1 s


# -- close() -------------------------------------------------------------------------------------

def probe_plant(path, n=3, **parameters) -> FmuPlant:
    return FmuPlant(FmuPlantSettings(fmu=str(path), parameters={k: float(v) for k, v in parameters.items()}),
                    np.zeros((n, 3)), 0.25)


@pytest.mark.parametrize("fmi", [2, 3])
def test_close_logs_a_refused_terminate_and_frees_every_instance(probe, fmi, caplog):
    plant = probe_plant(probe[fmi], bad_terminate=1)
    counters = Counters(plant)
    plant.reset()
    plant.step(0, np.ones((3, 2)))
    assert counters.live == 3
    with caplog.at_level(logging.WARNING, logger="cosim.plants.fmu"):
        plant.close()  # does not raise
    assert counters.live == 0 and counters.terminates == 3
    refused = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert [r.getMessage() for r in refused] == [
        f"fmi{fmi}Terminate returned Error (3) for robot{i} at t=0.25 s: probe: terminate refused (freeing it anyway)"
        for i in range(3)]
    assert plant._unzipped is None
    plant.close()  # twice is fine
    assert counters.terminates == 3


@pytest.mark.parametrize("fmi", [2, 3])
def test_close_frees_the_others_when_freeing_one_fails(probe, fmi, caplog):
    plant = probe_plant(probe[fmi])
    counters = Counters(plant)
    plant.reset()
    victim = plant._instances[1]
    fmu, name = victim.fmu, f"fmi{fmi}FreeInstance"
    real_free = getattr(fmu, name)

    def failing(*args):
        raise OSError("the binary refuses")

    setattr(fmu, name, failing)
    with caplog.at_level(logging.WARNING, logger="cosim.plants.fmu"):
        plant.close()
    assert counters.live == 1 and counters.terminates == 3  # robot1 alone is left
    assert [r.getMessage() for r in caplog.records] == [
        f"robot1 could not be released: {name} returned Error (3) for robot1 at t=0 s: the binary refuses"]
    assert [r.levelno for r in caplog.records] == [logging.ERROR]
    real_free(fmu.component)  # tidy up what close() left: the instance, then its binary
    fmu.freeLibrary()
    assert counters.live == 0


@pytest.mark.parametrize("fmi", [2, 3])
def test_an_instance_whose_do_step_failed_is_freed_without_terminate(probe, fmi):
    """FMI allows only freeInstance (or reset) after Error: close() skips terminate for robot0 only."""
    plant = probe_plant(probe[fmi], stop_kind=ERROR, stop_time=0.3)
    counters = Counters(plant)
    plant.reset()
    plant.step(0, np.ones((3, 2)))
    with pytest.raises(FmuCallError, match=rf"fmi{fmi}DoStep returned Error \(3\) for robot0 at t=0.25 s: "
                                           "probe: Error at t=0.25") as err:
        plant.step(1, np.ones((3, 2)))
    assert not isinstance(err.value, FmuStepError)
    plant.close()
    assert counters.live == 0 and counters.terminates == 2


def test_a_binary_that_does_not_load_is_an_invalid_input(built, tmp_path):
    """Loading the binary goes through the chokepoint too; the working directory is left as it was."""
    src = fmu_path("Unicycle", 3)
    junk = tmp_path / "junk.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(junk, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, b"not a shared library" if item.filename.startswith("binaries/") else data)
    cwd = Path.cwd()
    with pytest.raises(FmuMismatchError, match=r"cannot be instantiated: LoadLibrary returned Error \(3\) for robot0: "
                                               r"Failed to load shared library"):
        FmuPlant(FmuPlantSettings(fmu=str(junk)), Z0, 0.25)
    assert Path.cwd() == cwd
