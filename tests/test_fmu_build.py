"""The build step: shipped Modelica -> FMI 2.0 and 3.0 FMUs that validate and run in fmpy's own master."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from fmus.builder import SHIPPED, build_all, digest, fmu_path

pytestmark = pytest.mark.fmu

BUILT = [(m, fmi) for m in SHIPPED for fmi in (2, 3)]


@pytest.fixture(scope="module")
def built():
    return build_all()


@pytest.mark.parametrize("model, fmi", BUILT)
def test_shipped_fmus_validate_without_problems(built, model, fmi):
    path = fmu_path(model, fmi)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == f"{fmi}.0" and md.coSimulation is not None and md.modelExchange is None
    v = {x.name: x for x in md.modelVariables}
    assert [v[n].causality for n in ("v_d", "omega_d")] == ["input", "input"]
    assert [v[n].causality for n in ("x", "y", "theta")] == ["output"] * 3
    assert [v[n].causality for n in ("x0", "y0", "theta0")] == ["parameter"] * 3
    rtol = v["solver.rtol"]
    assert rtol.causality == "parameter" and float(rtol.start) <= 1e-8
    assert v["time"].causality == "independent"


def test_fmi_versions_share_the_equations_and_the_token(built):
    for model in SHIPPED:
        md2, md3 = (read_model_description(str(fmu_path(model, f))) for f in (2, 3))
        assert md2.guid == md3.guid  # instantiationToken: a digest of the lowered equations
        names2 = [(v.name, v.valueReference, v.causality) for v in md2.modelVariables]
        names3 = [(v.name, v.valueReference, v.causality) for v in md3.modelVariables]
        assert names2 == names3


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmpys_own_master_runs_the_kinematic_fmu_exactly(built, fmi):
    """A third-party master (fmpy.simulate_fmu) with constant inputs: the unicycle's circle arc."""
    v, w, x0, th0 = 0.2, 0.1, 1.0, 0.5
    res = simulate_fmu(str(fmu_path("Unicycle", fmi)), stop_time=10.0, output_interval=0.25,
                       start_values={"v_d": v, "omega_d": w, "x0": x0, "theta0": th0},
                       output=["x", "y", "theta"])
    t = res["time"]
    np.testing.assert_allclose(res["x"], x0 + v / w * (np.sin(th0 + w * t) - math.sin(th0)), atol=1e-9)
    np.testing.assert_allclose(res["y"], -v / w * (np.cos(th0 + w * t) - math.cos(th0)), atol=1e-9)
    np.testing.assert_allclose(res["theta"], th0 + w * t, atol=1e-12)


def test_build_only_rebuilds_what_changed(tmp_path):
    first = build_all(build_dir=tmp_path)
    assert [(b.model, b.fmi, b.rebuilt) for b in first] == [(m, f, True) for m, f in BUILT]
    assert all(validate_fmu(str(b.path)) == [] for b in first)
    second = build_all(build_dir=tmp_path)
    assert not any(b.rebuilt for b in second)
    (tmp_path / "fmi3" / "Unicycle.fmu").unlink()  # a missing output is rebuilt
    third = build_all(build_dir=tmp_path)
    assert [b.model for b in third if b.rebuilt] == ["Unicycle", "Unicycle"]
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "fmu", "build", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.count("up to date") == 4


def test_the_digest_follows_the_sources(tmp_path):
    a = tmp_path / "A.mo"
    a.write_text(SHIPPED["Unicycle"].read_text())
    before = digest(a)
    assert digest(a) == before
    a.write_text(a.read_text().replace("der(theta) = omega_d;", "der(theta) = 2 * omega_d;"))
    assert digest(a) != before
