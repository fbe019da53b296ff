"""Result destinations: checked before the work, written whole, a user's files never lost (issue 11, item 7).

Each refusal must come before the simulation (the run takes seconds; a refusal
milliseconds), exit with code 2 and one message naming the path, and leave
every file that was there untouched, with no partial directory left behind.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.outputs import MANIFEST, OutputError, atomic_directory, check_directory
from tests.conftest import SCENARIOS

PAPER = str(SCENARIOS / "paper_example_n2.yaml")
#: a run of a few steps on the oracle plant: fast, and enough to write a whole directory
SHORT = ["--set", "plant.model=exact_unicycle", "--set", "duration_s=2", "--quiet"]


def dmpc(*argv: str) -> int:
    return main(["run", PAPER, *SHORT, *argv])


@pytest.fixture
def no_run(monkeypatch):
    """A refusal must come before the simulation: starting one fails the test."""
    import cosim.engines.inproc

    def started(*a, **k):
        raise AssertionError("the run started although its destination is refused")

    monkeypatch.setattr(cosim.engines.inproc, "run_inproc", started)


def tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_a_directory_with_a_users_file_is_refused_and_kept(tmp_path, capsys, no_run):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my results")
    assert dmpc("--out", str(out)) == 2
    assert "not empty" in capsys.readouterr().err
    assert tree(out) == {"notes.txt": b"my results"}
    # --force does not help: dmpc did not write that directory
    assert dmpc("--out", str(out), "--force") == 2
    assert "was not written by dmpc" in capsys.readouterr().err
    assert tree(out) == {"notes.txt": b"my results"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_dot_dot_paths_are_resolved_before_they_are_judged(tmp_path, capsys, no_run):
    keep = tmp_path / "dir"
    (keep / "x").mkdir(parents=True)
    (keep / "data.csv").write_text("1,2,3")
    assert dmpc("--out", str(keep / "x" / "..")) == 2
    assert "not empty" in capsys.readouterr().err
    assert (keep / "data.csv").read_text() == "1,2,3" and (keep / "x").is_dir()


def test_a_file_is_refused_before_the_run(tmp_path, capsys, no_run):
    f = tmp_path / "result.txt"
    f.write_text("keep me")
    assert dmpc("--out", str(f)) == 2
    assert "is a file" in capsys.readouterr().err
    assert f.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.txt"]  # no FILE.partial*


def test_the_working_directory_is_refused(tmp_path, capsys, monkeypatch, no_run):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.txt").write_text("a")
    assert dmpc("--out", ".") == 2
    assert "working directory" in capsys.readouterr().err
    assert dmpc("--out", "..") == 2
    assert (tmp_path / "a.txt").read_text() == "a"


def test_a_read_only_directory_is_refused_before_the_run(tmp_path):
    """A read-only mount (root ignores permission bits), made in a user namespace of its own."""
    ro = tmp_path / "ro"
    ro.mkdir()
    script = (f"mount -t tmpfs -o ro none {ro} && exec {sys.executable} -m cosim.cli run {PAPER} "
              + " ".join(SHORT) + f" --out {ro}/run")
    done = subprocess.run(["unshare", "-r", "-m", "sh", "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "cannot write into" in done.stderr and "Read-only file system" in done.stderr
    assert "Traceback" not in done.stderr and "run directory" not in done.stdout


def test_force_replaces_an_earlier_run_of_dmpc_and_nothing_else(tmp_path, capsys):
    out = tmp_path / "run"
    assert dmpc("--out", str(out)) == 0
    first = json.loads((out / "summary.json").read_text())
    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    assert {"summary.json", "config.yaml", "trajectory.parquet"} <= listed
    assert dmpc("--out", str(out)) == 2  # no silent replacement
    assert "--force" in capsys.readouterr().err
    assert dmpc("--out", str(out), "--force", "--set", "duration_s=3") == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == 12 != first["steps"]
    # a file of the user's in an earlier run directory makes --force refuse, naming it
    (out / "my_analysis.ipynb").write_text("{}")
    assert dmpc("--out", str(out), "--force") == 2
    assert "my_analysis.ipynb" in capsys.readouterr().err
    assert (out / "my_analysis.ipynb").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no partial or old copies left


def test_default_destinations_never_overwrite(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert dmpc() == 0 and dmpc() == 0
    runs = sorted(p.name for p in (tmp_path / "results" / "runs").iterdir())
    assert runs == ["paper_example_n2", "paper_example_n2-1"]


def test_a_failing_body_leaves_the_old_result_and_a_visible_partial(tmp_path):
    out = tmp_path / "res"
    with atomic_directory(out) as tmp:
        (tmp / "table.md").write_text("v1")
    with pytest.raises(RuntimeError), atomic_directory(out, force=True) as tmp:
        (tmp / "table.md").write_text("v2, half")
        raise RuntimeError("plotting failed")
    assert (out / "table.md").read_text() == "v1"
    partial = [p for p in tmp_path.iterdir() if p.name.startswith("res.partial-")]
    assert len(partial) == 1 and (partial[0] / "table.md").read_text() == "v2, half"
    assert not (partial[0] / MANIFEST).exists()  # never mistaken for a finished result
    shutil.rmtree(partial[0])


def test_a_destination_changed_during_the_work_is_not_replaced(tmp_path):
    out = tmp_path / "res"
    with pytest.raises(OutputError, match="finished result is in"):
        with atomic_directory(out) as tmp:
            (tmp / "a").write_text("new")
            out.mkdir()
            (out / "someone_elses").write_text("x")
    assert tree(out) == {"someone_elses": b"x"}


def test_an_empty_directory_is_fine(tmp_path):
    (tmp_path / "empty").mkdir()
    assert check_directory(tmp_path / "empty") == (tmp_path / "empty").resolve()


def test_training_outputs_refuse_existing_files(tmp_path, capsys):
    data = tmp_path / "messages.parquet"
    data.write_bytes(b"precious")
    assert main(["train", "data", "--out", str(data), "--scenarios", "1", "--quiet"]) == 2
    assert "exists" in capsys.readouterr().err and data.read_bytes() == b"precious"
    card = tmp_path / "m.json"
    card.with_suffix(".npz").write_bytes(b"weights")
    assert main(["train", "pca", "--data", str(data), "--out", str(card)]) == 2
    assert card.with_suffix(".npz").read_bytes() == b"weights"
