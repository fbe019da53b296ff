"""The scenario: one validated YAML document per run, loaded in one pass.

:func:`load_scenario` (a file) and :func:`validate_scenario` (a mapping) do the
same four steps, in this order:

1. **names**: ``network: NAME`` becomes the shipped profile of that name
   (``configs/networks/NAME.yaml``); ``network: FILE.yaml`` a profile file;
2. **overrides**: each ``--set dotted.key=value`` (values parsed as YAML)
   changes the mapping *after* the names were resolved, so
   ``--set network.delay_ms=5`` refines the named profile, and
   ``--set network=NAME`` is resolved the same way as in the file;
3. **validation**: one pydantic schema (:class:`Scenario`, assembled from the
   settings each component owns); every problem raises :class:`ConfigError`
   naming the dotted field;
4. **paths**: the plant FMU and the codec model become absolute paths
   (:func:`resolve_paths`), so the resolved scenario (``config.yaml`` of a run
   directory, the file every DDS process is given) means the same anywhere.

Path rules (docs/configuration.md): a shipped plant is named by its build,
``Unicycle.fmu`` or ``fmi3/DiffDriveRobot.fmu``, found in the FMU build
directory (:func:`fmus.build_dir`); a shipped network profile or codec model by
its name (``lab_wifi``; ``autoencoder``, ``autoencoder_paper``, ``pca``, or no
model for the codec's default); a value ending in ``.fmu``/``.yaml``/``.json``
otherwise, or holding a ``/``, is a path, relative to the working directory.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator

from agents.settings import CodecSettings, ControllerSettings, FormationSettings, PolicySettings, Pose
from cosim.plants.settings import DEFAULT_FMU, ExactPlantSettings, FmuPlantSettings, plant_kind
from cosim.resources import is_name, shipped
from cosim.security import SecuritySettings
from cosim.sim_process import FaultSettings, Pacing
from dmpc.errors import ConfigError
from netem.settings import NetworkProfile

PlantSettings = Annotated[Union[Annotated[ExactPlantSettings, Tag("exact_unicycle")],
                                Annotated[FmuPlantSettings, Tag("fmu")]], Discriminator(plant_kind)]

#: bounds on what one run may ask for: beyond them a run would not finish, or not fit in memory
MAX_STEPS = 2_000_000  # T/δt: 2e6 steps hold ~0.5 GB of trajectory per 10 robots
MIN_DT_S = 1e-3
MAX_ROBOTS = 16  # the cost's C grows ~N²: N = 16 compiles in about a minute, N = 50 in over ten
MAX_HORIZON = 200
MAX_COORDINATE_M = 1e5  # the cost is ~q·x⁴·1e7: beyond 100 km it overflows what the solver can resolve

#: shipped plant FMUs, named by their build (FMI 2.0, or FMI 3.0 below fmi3/)
_SHIPPED_FMU = re.compile(r"^(fmi3/)?(Unicycle|DiffDriveRobot)\.fmu$")
#: the default model card of each codec that has one
DEFAULT_MODELS = {"autoencoder": "autoencoder", "pca": "pca"}


class Scenario(BaseModel):
    """A complete run: task, controller, plant, codec, network, engine."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    name: str = Field(description="scenario name, used in reports")
    seed: int = Field(0, description="seed of every random draw of the run")
    duration_s: float = Field(gt=0.0, description="simulated time T in s")
    max_runtime_s: Optional[float] = Field(None, gt=0.0, description="a limit on the run's clock (emulated "
                                           "on inproc, wall on dds): a run that reaches it before its last "
                                           "step stops, incomplete (None: no limit)")
    engine: Literal["inproc", "dds"] = "inproc"
    pacing: Pacing = Field("lockstep", description="lockstep: a step as soon as every input is in; realtime: "
                                                   "one step per δt, late inputs held; realtime-wait: at least "
                                                   "δt per step and never before every input (the paper's)")
    realtime_factor: float = Field(1.0, gt=0.0, le=1000.0, description="a paced run (realtime, realtime-wait) "
                                   "ticks every δt / realtime_factor on its clock: > 1 runs faster than real "
                                   "time, on a pace the agents can keep (lockstep is not paced)")
    robots: list[Pose] = Field(min_length=2, max_length=MAX_ROBOTS, description="initial pose of each robot")
    formation: FormationSettings
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = FmuPlantSettings(fmu=DEFAULT_FMU)
    codec: CodecSettings = CodecSettings()
    policy: PolicySettings = PolicySettings()
    network: NetworkProfile = NetworkProfile()
    security: Optional[SecuritySettings] = Field(None, description="DDS Security of every participant "
                                                 "(docs/security.md); None: an open network")
    faults: FaultSettings = FaultSettings()  # what a lost robot means (cosim.sim_process)

    @model_validator(mode="after")
    def _check(self) -> "Scenario":
        if len(self.robots) != len(self.formation.offsets):
            raise ValueError(
                f"robots has {len(self.robots)} entries but formation.offsets has "
                f"{len(self.formation.offsets)}: one offset per robot"
            )
        if self.engine == "dds" and self.network.backend == "ns3":
            raise ValueError("network.backend: ns3 runs on engine: inproc only (docs/ns3-backend.md)")
        if self.realtime_factor != 1.0 and self.pacing == "lockstep":
            raise ValueError(f"realtime_factor={self.realtime_factor:g} needs pacing: realtime or realtime-wait "
                             "(a lockstep run is not paced: it goes as fast as its agents)")
        paced_s = self.duration_s / self.realtime_factor
        if self.max_runtime_s is not None and self.max_runtime_s < paced_s:
            scaled = f" / realtime_factor={self.realtime_factor:g} = {paced_s:g} s" if self.realtime_factor != 1 else ""
            raise ValueError(f"max_runtime_s={self.max_runtime_s:g} s is below duration_s={self.duration_s:g} s"
                             f"{scaled}: no run could reach its end")
        c = self.controller
        if c.dt < MIN_DT_S:
            raise ValueError(f"controller.dt={c.dt:g} s is below the smallest supported step {MIN_DT_S:g} s")
        if c.horizon > MAX_HORIZON:
            raise ValueError(f"controller.horizon={c.horizon} exceeds {MAX_HORIZON} steps")
        ratio = self.duration_s / c.dt
        if ratio > MAX_STEPS:
            raise ValueError(f"duration_s={self.duration_s:g} s is {ratio:.3g} steps of controller.dt={c.dt:g} s; "
                             f"a run may have at most {MAX_STEPS} steps")
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ValueError(f"duration_s={self.duration_s} is not a whole number of controller.dt={c.dt}")
        far = [f"robots.{i}" for i, r in enumerate(self.robots) if max(abs(r.x), abs(r.y)) > MAX_COORDINATE_M]
        goal = self.formation.goal
        if max(abs(goal.x), abs(goal.y)) > MAX_COORDINATE_M:
            far.append("formation.goal")
        if far:
            raise ValueError(f"{', '.join(far)}: positions beyond {MAX_COORDINATE_M:g} m from the origin "
                             "are outside what the cost can resolve (it grows with the 4th power)")
        if self.security is not None and self.engine != "dds":
            raise ValueError(f"security: only engine: dds has participants to secure (engine is {self.engine!r})")
        return self

    @property
    def n(self) -> int:
        return len(self.robots)

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.controller.dt))

    @property
    def tick_s(self) -> float:
        """The run's clock time per step under pacing: δt / realtime_factor."""
        return self.controller.dt / self.realtime_factor


# -- 1. names -----------------------------------------------------------------------------------
def read_yaml(path: Path, what: str) -> Any:
    """The YAML document of ``path``; a ConfigError naming ``what`` and the file if it cannot be."""
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as err:
        raise ConfigError(f"{what} {str(path)!r} is not a text file ({err.reason} at byte {err.start})") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{what} {str(path)!r} is not valid YAML: {_yaml_problem(err)}") from None
    except OSError as err:
        raise ConfigError(f"{what} {str(path)!r} cannot be read: {err.strerror}") from None


def _yaml_problem(err: yaml.YAMLError) -> str:
    """One line: where and what (PyYAML's own message spans several lines with a drawing)."""
    mark = getattr(err, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return where + (getattr(err, "problem", None) or str(err).splitlines()[0])


def network_mapping(value: str) -> dict:
    """The profile ``network: value`` names: a shipped name, or a file (a ``.yaml`` path)."""
    if value.endswith((".yaml", ".yml")) or "/" in value:
        path = Path(value).expanduser()
        if not path.is_file():
            raise ConfigError(f"network: profile file {value!r} does not exist (a shipped profile is "
                              "named without .yaml, e.g. network: lab_wifi)")
    else:
        path = shipped("network", value, "network")
    doc = read_yaml(path, "network profile") or {}
    if not isinstance(doc, dict):
        raise ConfigError(f"network: {str(path)!r} holds a {type(doc).__name__}, not a mapping of settings")
    return doc


def _resolve_names(doc: dict) -> dict:
    if isinstance(doc.get("network"), str):
        doc["network"] = network_mapping(doc["network"])
    return doc


# -- 2. overrides -------------------------------------------------------------------------------
def _set_dotted(doc: dict, dotted: str, value: Any) -> None:
    node: Any = doc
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
    """Apply ``key.sub=value`` strings to a raw scenario mapping (values parsed as YAML, names resolved)."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected dotted.key=value")
        dotted, raw = (x.strip() for x in item.split("=", 1))
        if not dotted or any(not part for part in dotted.split(".")):
            raise ConfigError(f"--set {item!r}: {dotted!r} is not a dotted key")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as err:  # includes tags like !!python/object, which safe_load refuses
            raise ConfigError(f"--set {item!r}: the value is not plain YAML ({_yaml_problem(err)})") from None
        try:
            _set_dotted(doc, dotted, value)
        except (ValueError, IndexError, TypeError, AttributeError) as err:
            raise ConfigError(f"--set {item!r}: {dotted!r} does not fit the scenario ({err})") from None
        if dotted == "network":
            _resolve_names(doc)
    return doc


# -- 3. validation ------------------------------------------------------------------------------
def format_validation_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        got = "" if e["type"] in ("missing", "value_error") else f" (got {_short(e.get('input'))})"
        # whole-scenario checks name their fields in the message itself
        lines.append(f"{loc}: {msg}{got}" if loc else f"{msg}{got}")
    return "; ".join(lines)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


# -- 4. paths -----------------------------------------------------------------------------------
def fmu_path(value: str) -> Path:
    """The FMU ``plant.fmu: value`` names: a shipped plant's build, or a path."""
    from fmus import build_dir

    if _SHIPPED_FMU.match(value):
        return build_dir() / value
    return Path(value).expanduser().absolute()


def model_path(codec: CodecSettings) -> Optional[Path]:
    """The model card ``codec.model`` names (None: the codec needs none)."""
    model = codec.model if codec.model is not None else DEFAULT_MODELS.get(codec.name)
    if model is None:
        return None
    if model.endswith(".json") or "/" in model:  # a card of one's own
        return Path(model).expanduser().absolute()
    return shipped("model", model, "codec.model")


def resolve_paths(s: Scenario) -> Scenario:
    """``s`` with its FMU, model and security directory as absolute paths (whether they exist is checked when used)."""
    update: dict[str, Any] = {}
    if isinstance(s.plant, FmuPlantSettings):
        update["plant"] = s.plant.model_copy(update={"fmu": str(fmu_path(s.plant.fmu))})
    model = model_path(s.codec)
    if model is not None:
        update["codec"] = s.codec.model_copy(update={"model": str(model)})
    if s.security is not None:
        update["security"] = SecuritySettings(dir=str(Path(s.security.dir).expanduser().absolute()))
    return s.model_copy(update=update) if update else s


def input_files(s: Scenario) -> list[Path]:
    """The files a resolved scenario reads besides itself: its FMU and its codec's model card.

    (The card records the SHA-256 of its weights, so the card's bytes stand for both.)"""
    files = [Path(s.plant.fmu)] if isinstance(s.plant, FmuPlantSettings) else []
    model = model_path(s.codec)
    return files + ([model] if model is not None else [])


# -- the one pass -------------------------------------------------------------------------------
def validate_scenario(doc: Any, overrides: Optional[list[str]] = None) -> Scenario:
    """Resolve names, apply overrides, validate and resolve paths of a raw mapping."""
    if not isinstance(doc, dict):
        raise ConfigError(f"a scenario must be a mapping, got {type(doc).__name__}")
    doc = apply_overrides(_resolve_names(copy.deepcopy(doc)), overrides or [])
    try:
        s = Scenario.model_validate(doc)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err)) from None
    return resolve_paths(s)


def scenario_file(path: str | Path) -> Path:
    """The scenario file ``path`` names: a YAML file, or the name of a shipped scenario."""
    p = Path(path).expanduser()
    if p.is_file():
        return p
    if is_name(str(path)) and not str(path).endswith((".yaml", ".yml")):
        return shipped("scenario", str(path), "scenario")
    if p.is_dir():
        raise ConfigError(f"scenario file {str(path)!r} is a directory")
    raise ConfigError(f"scenario file {str(path)!r} does not exist")


def load_scenario(path: str | Path, overrides: Optional[list[str]] = None) -> Scenario:
    """Read a scenario file (or a shipped scenario by name), override and validate it."""
    path = scenario_file(path)
    doc = read_yaml(path, "scenario file")
    if doc is None:
        raise ConfigError(f"{path}: empty file")
    return validate_scenario(doc, overrides)


def dump_scenario(s: Scenario) -> str:
    """The resolved scenario as YAML (every default spelled out, paths absolute)."""
    return yaml.safe_dump(s.model_dump(mode="json"), sort_keys=False)
