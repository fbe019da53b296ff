"""The scenario schema: bad input gives one clear message naming the field, exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from cosim.cli import main
from cosim.config import ConfigError, apply_overrides, load_scenario, validate_scenario
from tests.conftest import SCENARIOS, scenario_doc

PAPER = SCENARIOS / "paper_example_n2.yaml"


@pytest.mark.parametrize("change, field, words", [
    (["controller.dt=0"], "controller.dt", "greater than 0"),
    (["controller.dt=-0.25"], "controller.dt", "greater than 0"),
    (["controller.horizon=abc"], "controller.horizon", "integer"),
    (["controller.bogus=1"], "controller.bogus", "Extra inputs"),
    (["colour=red"], "colour", "Extra inputs"),
    (["formation.offsets=[[1, 0], [1, 0]]"], "formation", "consistency condition"),
    (["robots.0.x=.nan"], "robots.0.x", "finite"),
    (["controller.beta=1.5"], "controller.beta", "less than 1"),
    (["controller.bounds.v=[0.1, 0.4]"], "controller.bounds.v", "lower < 0 < upper"),
    (["duration_s=10.1"], "duration_s", "whole number"),
    (["codec.dtype=int8"], "codec.dtype", "float64"),
    (["engine=mpi"], "engine", "inproc"),
])
def test_invalid_fields_are_named(change, field, words):
    with pytest.raises(ConfigError) as info:
        load_scenario(PAPER, change)
    msg = str(info.value)
    assert msg.startswith(field) or f"; {field}" in msg or field in msg.split(":")[0]
    assert words in msg


def test_offsets_must_match_robots():
    doc = scenario_doc("paper_example_n2")
    doc["formation"]["offsets"] = [[-1, 0], [0.5, 0], [0.5, 0]]
    with pytest.raises(ConfigError, match="one offset per robot"):
        validate_scenario(doc)


def test_missing_file_and_bad_yaml_are_named(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(bad)
    garbage = tmp_path / "garbage.yaml"
    garbage.write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(ConfigError, match="garbage.yaml' is not a text file"):
        load_scenario(garbage)
    with pytest.raises(ConfigError, match="is a directory"):
        load_scenario(tmp_path)


@pytest.mark.parametrize("item, words", [
    ("seed=[unclosed", "not plain YAML"),
    ("seed=!!python/object/apply:os.system [echo hi]", "not plain YAML"),
    ("robots.7.x=1", "does not fit the scenario"),
    ("=1", "not a dotted key"),
    ("a..b=1", "not a dotted key"),
])
def test_bad_overrides_are_named(item, words):
    with pytest.raises(ConfigError, match=words):
        load_scenario(PAPER, [item])


@pytest.mark.parametrize("change, words", [
    (["controller.dt=1e-300"], "below the smallest supported step"),
    (["duration_s=1e12"], "at most 2000000 steps"),
    (["controller.horizon=100000"], "exceeds 200"),
    (["robots.0.x=1e100"], "robots.0: positions beyond"),
    (["formation.goal.y=-1e7"], "formation.goal: positions beyond"),
])
def test_what_a_run_may_ask_for_is_bounded(change, words):
    with pytest.raises(ConfigError, match=words):
        load_scenario(PAPER, change)


def test_unknown_network_profile_is_named_with_the_choices():
    with pytest.raises(ConfigError, match="network: no shipped network 'moon' .shipped: .*lab_wifi"):
        load_scenario(PAPER, ["network=moon"])


def test_an_override_refines_a_named_profile_instead_of_replacing_it():
    base = load_scenario(PAPER, ["network=lab_wifi"]).network
    s = load_scenario(PAPER, ["network=lab_wifi", "network.delay_ms=5"])
    assert s.network.delay_ms == 5.0 and base.delay_ms == 2.0
    assert s.network.model_dump(exclude={"delay_ms"}) == base.model_dump(exclude={"delay_ms"})
    assert s.network.shared_medium is not None and s.network.loss.rate == 0.01


def test_a_profile_name_is_never_a_path(tmp_path, monkeypatch):
    outside = tmp_path / "x.yaml"
    outside.write_text("name: outside\ndelay_ms: 7\n")
    monkeypatch.chdir(tmp_path / "..")
    for name in ("../x", "..", "a/../../x", "/etc/passwd"):
        with pytest.raises(ConfigError, match="network"):
            load_scenario(PAPER, [f"network={name}"])
    # a profile of one's own is a file path, said so by its .yaml
    assert load_scenario(PAPER, [f"network={outside}"]).network.delay_ms == 7.0


def test_shipped_scenarios_load_by_name_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_scenario("paper_example_n2") == load_scenario(PAPER)
    with pytest.raises(ConfigError, match="no shipped scenario 'paper_example_n9'"):
        load_scenario("paper_example_n9")


def test_overrides_parse_yaml_values_and_reach_nested_keys():
    doc = apply_overrides({"a": {"b": 1}, "l": [1, 2]}, ["a.b=2.5", "a.c=[1, 2]", "l.1=x", "d.e=true"])
    assert doc == {"a": {"b": 2.5, "c": [1, 2]}, "l": [1, "x"], "d": {"e": True}}
    with pytest.raises(ConfigError, match="expected dotted.key=value"):
        apply_overrides({}, ["novalue"])


def test_defaults_are_the_papers_parameters():
    s = load_scenario(PAPER)
    c = s.controller
    assert (c.horizon, c.dt, c.iterations, c.alpha_bar, c.beta, c.sigma) == (20, 0.25, 3, 0.1, 0.5, 0.5)
    assert c.weights.q == (1.0, 5.0, 0.1) and c.weights.r == (0.125, 0.0125)
    assert c.cost_scale == 1e7 and s.steps == 800


def test_cli_exits_2_with_one_message(tmp_path, capsys):
    code = main(["run", str(PAPER), "--set", "controller.dt=0", "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "controller.dt" in err
    assert not (tmp_path / "r").exists()


def test_console_script_exit_code(tmp_path):
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(tmp_path / "none.yaml")],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "does not exist" in done.stderr


def test_every_settings_field_is_documented():
    """Keeps the schema self-describing: each controller/codec/policy field has a description."""
    from agents.settings import CodecSettings, ControllerSettings, PolicySettings

    for model in (ControllerSettings, CodecSettings, PolicySettings):
        for name, f in model.model_fields.items():
            if name in ("weights", "bounds", "name", "dtype"):
                continue
            assert f.description, f"{model.__name__}.{name} has no description"


def test_resolved_config_round_trips(tmp_path):
    from cosim.config import dump_scenario

    s = load_scenario(PAPER)
    again = validate_scenario(yaml.safe_load(dump_scenario(s)))
    assert again == s


def test_missing_codec_model_exits_2_naming_the_file(tmp_path, capsys):
    code = main(["run", str(PAPER), "--set", "codec.name=autoencoder", "--set", "codec.model=nope.json",
                 "--out", str(tmp_path / "r"), "--quiet"])
    assert code == 2 and "nope.json" in capsys.readouterr().err
