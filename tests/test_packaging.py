"""The distribution works installed, not only as an editable checkout (issue 12, item 2).

``pip install .`` (a real, non-editable install) into a directory of its own; then,
from another working directory and with that directory first on the path, the
installed ``dmpc`` builds the shipped plant FMUs from its packaged Modelica sources
and runs a shipped scenario by name. Nothing may come from the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
import tomllib

from tests.conftest import ROOT


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in ROOT.glob("*/**/__init__.py")
             if not any(part.startswith(".") or part in ("tests", "build", "benchmarks") for part in
                        p.relative_to(ROOT).parts)}
    found = {name.replace("configs", "cosim.configs", 1) if name == "configs" else name for name in found}
    assert found == listed


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``pip install .`` of a copy of the checkout (setuptools leaves build/ in its source tree)."""
    source, target = tmp_path_factory.mktemp("source") / "dmpc-cosim", tmp_path_factory.mktemp("site")
    skip = shutil.ignore_patterns(".*", "build", "data", "results", "__pycache__", "*.egg-info", "*.fmu")
    shutil.copytree(ROOT, source, ignore=skip)
    done = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                           "--target", str(target), str(source)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return target


def run_installed(target, cwd, *argv, env=None, timeout=600):
    environ = dict(os.environ, PYTHONPATH=str(target), **(env or {}))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *argv], cwd=cwd, env=environ,
                          capture_output=True, text=True, timeout=timeout)


def test_the_installed_package_holds_its_data(installed):
    for rel in ("cosim/configs/scenarios/paper_example_n2.yaml", "cosim/configs/networks/lab_wifi.yaml",
                "cosim/configs/models/autoencoder.json", "cosim/configs/models/autoencoder.npz",
                "fmus/Unicycle.mo", "fmus/DiffDriveRobot.mo", "fmus/templates/fmu_core.h",
                "netem/messages.idl", "agents/iteration.c", "dmpc/errors.py", "training/fit.py"):
        assert (installed / rel).is_file(), rel


def test_installed_dmpc_builds_the_plants_and_runs_a_shipped_scenario_elsewhere(installed, tmp_path):
    work = tmp_path / "elsewhere"
    work.mkdir()
    fmus = tmp_path / "fmu-cache"
    env = {"DMPC_FMU_DIR": str(fmus)}
    where = subprocess.run([sys.executable, "-c", "import cosim, fmus; print(cosim.__file__); print(fmus.build_dir())"],
                           cwd=work, env=dict(os.environ, PYTHONPATH=str(installed), **env),
                           capture_output=True, text=True)
    assert where.stdout.splitlines() == [str(installed / "cosim" / "__init__.py"), str(fmus)]
    built = run_installed(installed, work, "fmu", "build", env=env)
    assert built.returncode == 0, built.stderr
    assert (fmus / "Unicycle.fmu").is_file() and (fmus / "fmi3" / "DiffDriveRobot.fmu").is_file()
    done = run_installed(installed, work, "run", "paper_example_n2", "--set", "duration_s=10", "--quiet",
                         "--set", "codec.name=autoencoder", "--out", "run", env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    sm = json.loads((work / "run" / "summary.json").read_text())
    assert sm["complete"] and sm["steps"] == 40 and sm["payload_bytes_per_message"] == 80
    config = (work / "run" / "config.yaml").read_text()
    assert str(fmus / "Unicycle.fmu") in config and str(installed / "cosim" / "configs" / "models") in config
