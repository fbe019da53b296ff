"""The scenario schema: one validated YAML document per run.

``load_scenario(path, overrides)`` reads the file, applies ``--set dotted.key=value``
overrides (values parsed as YAML), validates, and raises :class:`ConfigError`
whose message names every offending field. The CLI turns that into exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator

from agents.settings import CodecSettings, ControllerSettings, FormationSettings, PolicySettings, Pose
from cosim.plants.settings import DEFAULT_FMU, ExactPlantSettings, FmuPlantSettings, plant_kind
from dmpc.errors import ConfigError
from netem.settings import NetworkProfile

#: repository root: shipped scenarios, network profiles and models live below it
PROJECT_ROOT = Path(__file__).resolve().parents[1]


PlantSettings = Annotated[Union[Annotated[ExactPlantSettings, Tag("exact_unicycle")],
                                Annotated[FmuPlantSettings, Tag("fmu")]], Discriminator(plant_kind)]


class Scenario(BaseModel):
    """A complete run: task, controller, plant, codec, network, engine."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: str = Field(description="scenario name, used in reports")
    seed: int = Field(0, description="seed of every random draw of the run")
    duration_s: float = Field(gt=0.0, description="simulated time T in s")
    engine: Literal["inproc", "dds"] = "inproc"
    pacing: Literal["lockstep", "realtime"] = "lockstep"
    robots: list[Pose] = Field(min_length=2, description="initial pose of each robot")
    formation: FormationSettings
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = FmuPlantSettings(fmu=DEFAULT_FMU)
    codec: CodecSettings = CodecSettings()
    policy: PolicySettings = PolicySettings()
    network: NetworkProfile = NetworkProfile()

    @model_validator(mode="after")
    def _check(self) -> "Scenario":
        if len(self.robots) != len(self.formation.offsets):
            raise ValueError(
                f"robots has {len(self.robots)} entries but formation.offsets has "
                f"{len(self.formation.offsets)}: one offset per robot"
            )
        ratio = self.duration_s / self.controller.dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ValueError(
                f"duration_s={self.duration_s} is not a whole number of controller.dt={self.controller.dt}"
            )
        return self

    @property
    def n(self) -> int:
        return len(self.robots)

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.controller.dt))


def _set_dotted(doc: dict, dotted: str, value: Any) -> None:
    node = doc
    parts = dotted.split(".")
    for part in parts[:-1]:
        if isinstance(node, list):
            node = node[int(part)]
            continue
        if not isinstance(node.get(part), (dict, list)):
            node[part] = {}
        node = node[part]
    if isinstance(node, list):
        node[int(parts[-1])] = value
    else:
        node[parts[-1]] = value


def apply_overrides(doc: dict, overrides: list[str]) -> dict:
    """Apply ``key.sub=value`` strings to a raw scenario mapping (values parsed as YAML)."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected dotted.key=value")
        dotted, raw = item.split("=", 1)
        try:
            _set_dotted(doc, dotted.strip(), yaml.safe_load(raw))
        except (ValueError, IndexError, TypeError) as err:
            raise ConfigError(f"--set {item!r}: {err}") from None
    return doc


def _resolve_network(doc: dict) -> dict:
    """``network: NAME`` refers to ``configs/networks/NAME.yaml``."""
    net = doc.get("network")
    if isinstance(net, str):
        path = PROJECT_ROOT / "configs" / "networks" / f"{net}.yaml"
        if not path.is_file():
            raise ConfigError(f"network: no profile {net!r} (looked for {path})")
        doc["network"] = yaml.safe_load(path.read_text()) or {}
    return doc


def format_validation_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        got = "" if e["type"] in ("missing", "value_error") else f" (got {e.get('input')!r})"
        # whole-scenario checks name their fields in the message itself
        lines.append(f"{loc}: {msg}{got}" if loc else f"{msg}{got}")
    return "; ".join(lines)


def validate_scenario(doc: Any) -> Scenario:
    """Validate a raw mapping, raising :class:`ConfigError` naming each bad field."""
    if not isinstance(doc, dict):
        raise ConfigError(f"a scenario must be a mapping, got {type(doc).__name__}")
    try:
        return Scenario.model_validate(_resolve_network(doc))
    except ValidationError as err:
        raise ConfigError(format_validation_error(err)) from None


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read, override and validate a scenario file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"scenario file {str(path)!r} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    if doc is None:
        raise ConfigError(f"{path}: empty file")
    return validate_scenario(apply_overrides(doc, overrides or []))


def dump_scenario(s: Scenario) -> str:
    """The resolved scenario as YAML (every default spelled out)."""
    return yaml.safe_dump(s.model_dump(mode="json"), sort_keys=False)

