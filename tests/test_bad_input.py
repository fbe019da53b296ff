"""Bad input gets one clear message naming the problem, exit code 2, no traceback, nothing lost
(issue 11, item 7): a table of malformed configs, files and arguments through the real command line.

Each case runs ``dmpc`` in-process (``cosim.cli.main``) and checks: exit code 2, exactly one line
on stderr starting ``dmpc: invalid input:``, the words that name the problem, no traceback, and
no run started (the engine is replaced by one that fails the test).
"""

from __future__ import annotations

import pytest

from cosim.cli import main
from tests.conftest import SCENARIOS

PAPER = str(SCENARIOS / "paper_example_n2.yaml")


@pytest.fixture
def no_run(monkeypatch):
    import cosim.engines.dds
    import cosim.engines.inproc

    def started(*a, **k):
        raise AssertionError("a run started on invalid input")

    monkeypatch.setattr(cosim.engines.inproc, "run_inproc", started)
    monkeypatch.setattr(cosim.engines.dds, "run_dds", started)


def files(tmp_path):
    """Malformed files of every kind, by name."""
    made = {}
    for name, content in {
        "garbage.yaml": bytes(range(256)) * 8,
        "empty.yaml": b"",
        "list.yaml": b"- 1\n- 2\n",
        "tabs.yaml": b"name: x\n\tseed: 1\n",
        "unclosed.yaml": b"name: [x\n",
        "net.yaml": b"- not a mapping\n",
        "card.json": b"{not json",
        "model.json": b'{"format": "dmpc-codec-model/1", "kind": "autoencoder", "weights": "none.npz"}',
    }.items():
        (tmp_path / name).write_bytes(content)
        made[name] = str(tmp_path / name)
    (tmp_path / "adir").mkdir()
    made["adir"] = str(tmp_path / "adir")
    return made


CASES = [
    # (argv after "dmpc", words the message must contain); "{f:name}" is a file of files()
    (["run", "{f:garbage.yaml}"], "is not a text file"),
    (["run", "{f:empty.yaml}"], "empty file"),
    (["run", "{f:list.yaml}"], "must be a mapping"),
    (["run", "{f:tabs.yaml}"], "not valid YAML"),
    (["run", "{f:unclosed.yaml}"], "not valid YAML"),
    (["run", "{f:adir}"], "is a directory"),
    (["run", "nope.yaml"], "does not exist"),
    (["run", "no_such_scenario"], "no shipped scenario"),
    (["run", PAPER, "--set", "controller.dt=1e-300"], "smallest supported step"),
    (["run", PAPER, "--set", "duration_s=1e12"], "at most 2000000 steps"),
    (["run", PAPER, "--set", "robots.0.x=1e100"], "robots.0: positions beyond"),
    (["run", PAPER, "--set", "robots.0.x=.inf"], "robots.0.x"),
    (["run", PAPER, "--set", "controller.horizon=0"], "controller.horizon"),
    (["run", PAPER, "--set", "controller.iterations=-3"], "controller.iterations"),
    (["run", PAPER, "--set", "seed=[unclosed"], "not plain YAML"),
    (["run", PAPER, "--set", "seed=!!python/object/apply:os.system [id]"], "not plain YAML"),
    (["run", PAPER, "--set", "novalue"], "expected dotted.key=value"),
    (["run", PAPER, "--set", "=3"], "not a dotted key"),
    (["run", PAPER, "--set", "robots.9.x=1"], "does not fit the scenario"),
    (["run", PAPER, "--set", "network=../x"], "profile file '../x' does not exist"),
    (["run", PAPER, "--set", "network=moon"], "no shipped network 'moon'"),
    (["run", PAPER, "--set", "network={f:net.yaml}"], "not a mapping of settings"),
    (["run", PAPER, "--set", "network.delay_ms=-5"], "network.delay_ms"),
    (["run", PAPER, "--set", "network.loss={model: bernoulli, rate: 2}"], "network.loss"),
    (["run", PAPER, "--set", "network.events=[{start_s: 5, end_s: 1, outage: true}]"], "end_s"),
    (["run", PAPER, "--set", "codec.name=zip"], "codec.name"),
    (["run", PAPER, "--set", "codec.name=autoencoder", "--set", "codec.model={f:card.json}"],
     "not a readable JSON model card"),
    (["run", PAPER, "--set", "codec.name=autoencoder", "--set", "codec.model={f:model.json}"], "weights file"),
    (["run", PAPER, "--set", "codec.name=autoencoder", "--set", "codec.model=../../etc/x"], "does not exist"),
    (["run", PAPER, "--set", "plant.fmu=plant.zip"], "must name a .fmu file"),
    (["run", PAPER, "--set", "plant.fmu=/no/such/plant.fmu"], "not found"),
    (["run", PAPER, "--set", "engine=mpi"], "engine"),
    (["run", PAPER, "--set", "pacing=fast"], "pacing"),
    (["run", PAPER, "--set", "formation.offsets=[[1, 0], [1, 0]]"], "consistency condition"),
    (["run", PAPER, "--out", "{f:garbage.yaml}"], "is a file"),
    (["run", PAPER, "--out", "."], "working directory"),
    (["agent", PAPER, "--robot", "5", "--domain", "7"], "--robot 5"),
    (["agent", PAPER, "--robot", "0", "--domain", "999"], "domain id"),
    (["agent", PAPER, "--robot", "0", "--domain", "7", "--interface", "eth0"], "--peer"),
    (["agent", PAPER, "--robot", "0", "--domain", "7", "--interface", "eth0", "--peer", "bad host!"], "peer"),
    (["sim", PAPER, "--domain", "7", "--recorders", "-1"], "--recorders"),
    (["train", "fit", "--data", "{f:card.json}"], "not a readable parquet file"),
    (["train", "pca", "--data", "/no/such.parquet"], "does not exist"),
    (["fmu", "check", "{f:garbage.yaml}"], "must name a .fmu file"),
]


@pytest.mark.parametrize("argv, words", CASES, ids=[" ".join(c[0][:4])[:60] for c in CASES])
def test_bad_input_is_named_in_one_line_with_exit_2(argv, words, tmp_path, capsys, monkeypatch, no_run):
    monkeypatch.chdir(tmp_path)
    f = files(tmp_path)
    argv = [a.replace("{f:" + name + "}", path) for a in argv for name, path in [next(
        ((n, p) for n, p in f.items() if "{f:" + n + "}" in a), ("", ""))]]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("dmpc: invalid input: ") and err.count("\n") == 1, err
    assert words in err and "Traceback" not in err


def test_the_table_is_large_enough():
    assert len(CASES) >= 30
