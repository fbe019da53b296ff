"""Shared fixtures: scenarios built from the shipped files with explicit plants."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from cosim.config import validate_scenario

#: the repository checkout the tests run in (its docs, IDL and shipped files)
ROOT = Path(__file__).resolve().parents[1]

SCENARIOS = ROOT / "configs" / "scenarios"


def scenario_doc(name: str, **changes) -> dict:
    """Raw mapping of a shipped scenario with top-level keys replaced."""
    doc = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    doc.update(changes)
    return doc


@pytest.fixture
def paper_exact():
    """The paper example on the exact unicycle plant (the oracle)."""
    return validate_scenario(scenario_doc("paper_example_n2", plant={"model": "exact_unicycle"}))


@pytest.fixture
def project_root() -> Path:
    return ROOT
