"""Shared fixtures: scenarios built from the shipped files with explicit plants."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from cosim.config import PROJECT_ROOT, validate_scenario

SCENARIOS = PROJECT_ROOT / "configs" / "scenarios"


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
    return PROJECT_ROOT
