"""Keeps the documentation honest: the files it names exist, the commands it shows parse as shown."""

from __future__ import annotations

import re
import shlex

import pytest

from cosim.cli import build_parser
from tests.conftest import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "fmus" / "README.md",
        ROOT / "configs" / "models" / "README.md"]


def _paths(text: str) -> set[str]:
    found = set(re.findall(r"`((?:agents|cosim|netem|configs|fmus|benchmarks|tests|training|dmpc|docs)/[\w./-]+)`",
                           text))
    placeholder = re.compile(r"<|\*|\b[A-Z]{2,}\b")  # <name>, *.yaml, NAME.yaml
    return {p for p in found if not placeholder.search(p)}


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name if p.parent == ROOT else f"{p.parent.name}/{p.name}")
def test_named_files_exist(doc):
    missing = sorted(p for p in _paths(doc.read_text()) if not (ROOT / p.split(":")[0]).exists())
    assert not missing, f"{doc.name} names files that do not exist: {missing}"


def _commands(text: str) -> list[list[str]]:
    lines = re.findall(r"^\s*(?:\.venv/bin/)?dmpc (.+)$", text, flags=re.M)
    return [shlex.split(line.split("  #")[0].split(" # ")[0]) for line in lines]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name if p.parent == ROOT else f"{p.parent.name}/{p.name}")
def test_shown_commands_parse(doc):
    """Every ``dmpc ...`` line parses with the real parser: a sub-command or option that does not
    exist, or a missing required argument, fails here (argparse exits with code 2)."""
    parser = build_parser()
    for argv in _commands(doc.read_text()):
        try:
            parser.parse_args(argv)
        except SystemExit as done:
            pytest.fail(f"{doc.name}: `dmpc {' '.join(argv)}` does not parse (exit {done.code})")


def test_a_wrong_option_would_be_caught():
    """The check itself can fail: a misspelt option is refused by the parser."""
    with pytest.raises(SystemExit) as done:
        build_parser().parse_args(["run", "paper_example_n2", "--outt", "x"])
    assert done.value.code == 2
