"""Keeps the documentation honest: the files it names exist, the commands it shows parse."""

from __future__ import annotations

import re
import shlex

import pytest

from cosim.cli import main
from tests.conftest import ROOT

DOCS = [ROOT / "README.md", ROOT / "docs" / "architecture.md"]


def _paths(text: str) -> set[str]:
    found = set(re.findall(r"`((?:agents|cosim|netem|configs|fmus|benchmarks|tests)/[\w./-]+)`", text))
    placeholder = re.compile(r"<|\*|\b[A-Z]{2,}\b")  # <name>, *.yaml, NAME.yaml
    return {p for p in found if not placeholder.search(p)}


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_files_exist(doc):
    missing = sorted(p for p in _paths(doc.read_text()) if not (ROOT / p.split(":")[0]).exists())
    assert not missing, f"{doc.name} names files that do not exist: {missing}"


def _commands(text: str) -> list[list[str]]:
    lines = re.findall(r"^\s*(?:\.venv/bin/)?dmpc (.+)$", text, flags=re.M)
    return [shlex.split(line.split("#")[0]) for line in lines]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_shown_commands_parse(doc, capsys):
    for argv in _commands(doc.read_text()):
        # the sub-command must exist and accept the options shown; --help stops before running
        with pytest.raises(SystemExit) as done:
            main([*argv, "--help"])
        assert done.value.code == 0, f"dmpc {' '.join(argv)}"
