"""A sweep spec: a base scenario, fixed overrides, and the axes of a Cartesian grid (docs/sweeps.md).

A spec file (``configs/sweeps/*.yaml``)::

    name: capacity_loss
    base: parallel_parking_4          # a scenario file (relative to the spec) or a shipped name
    set: [policy.name=no-wait]        # dotted overrides of every run, as `dmpc run --set`
    grid:
      controller.iterations: [3, 10]  # an axis: a dotted key and its values
      codec:                          # a named axis: label -> the dotted keys it sets
        FC: {codec.name: identity}
        RC float16: {codec.name: autoencoder, codec.dtype: float16}
    repeat: 1                         # R > 1: R seeds drawn from the base seed per grid point

Every point is resolved by the scenario loader (:func:`cosim.config.load_scenario`):
names, then the overrides (``set``, the point's keys, the seed), then validation,
in the one pass of ``dmpc run --set``. A point that does not validate stops the
sweep before any run, naming the point.
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from cosim.config import (Scenario, dump_scenario, format_validation_error, input_files, load_scenario, read_yaml,
                          scenario_file)
from cosim.resources import is_name, root
from dmpc.errors import ConfigError

Axis = Union[list[Any], dict[str, dict[str, Any]]]


class SweepSpec(BaseModel):
    """What ``dmpc sweep SPEC.yaml`` runs."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", description="sweep name; default output results/sweeps/NAME")
    base: str = Field(description="base scenario: a file (relative to the spec file) or a shipped name")
    set: Union[list[str], dict[str, Any]] = Field([], description="overrides of every run: dotted.key=value "
                                                                  "strings, or a mapping dotted.key -> value")
    grid: dict[str, Axis] = Field(min_length=1, description="axes: dotted key -> values, or label -> overrides")
    repeat: int = Field(1, ge=1, le=10_000, description="runs per grid point, each with its own drawn seed")

    @property
    def overrides(self) -> list[str]:
        """``set`` as ``--set`` strings."""
        if isinstance(self.set, dict):
            return [f"{k}={yaml_value(v)}" for k, v in self.set.items()]
        return list(self.set)


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its grid values (labels for named axes), seed and resolved scenario."""

    values: dict[str, Any]
    scenario: Scenario

    @cached_property
    def key(self) -> str:
        """The run's cache key: a hash of its resolved config (every default spelled out) and of the
        bytes of the files it reads, so a retrained model or a rebuilt FMU under the same name runs again."""
        h = hashlib.sha256(dump_scenario(self.scenario).encode())
        for f in input_files(self.scenario):
            h.update(f"|{f}|".encode() + (f.read_bytes() if f.is_file() else b"(missing)"))
        return h.hexdigest()[:20]


def yaml_value(value: Any) -> str:
    """``value`` as one line of YAML that parses back to it (``--set`` values are YAML)."""
    return yaml.safe_dump(value, default_flow_style=True, width=1 << 30).removesuffix("...\n").strip()


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    """``--grid KEY=V1,V2,...`` options as axes (each value parsed as YAML, like ``--set``)."""
    axes: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise ConfigError(f"--grid {item!r}: expected dotted.key=V1,V2,...")
        try:
            values = yaml.safe_load(f"[{raw}]")
        except yaml.YAMLError:
            raise ConfigError(f"--grid {item!r}: the values are not a comma-separated YAML list") from None
        if key in axes:
            raise ConfigError(f"--grid {key}: given twice")
        axes[key] = values
    return axes


def spec_file(target: str) -> Optional[Path]:
    """The sweep spec ``target`` names: a file holding a mapping with ``grid``, or a shipped spec's name
    (``configs/sweeps/NAME.yaml``); None if it names neither (then it may be a base scenario)."""
    path = Path(target).expanduser()
    if not path.is_file() and is_name(target):
        path = root() / "sweeps" / f"{target.removesuffix('.yaml')}.yaml"
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return None
    return path if isinstance(doc, dict) and "grid" in doc else None


def load_spec(path: Path) -> tuple[SweepSpec, Path]:
    """A spec file and the base scenario file it names."""
    doc = read_yaml(Path(path), "sweep spec")
    try:
        spec = SweepSpec.model_validate(doc)
    except ValidationError as err:
        raise ConfigError(f"sweep spec {str(path)!r}: {format_validation_error(err)}") from None
    relative = Path(path).parent / spec.base
    return spec, relative if relative.is_file() else scenario_file(spec.base)


def _axis_settings(key: str, axis: Axis) -> list[tuple[Any, list[str]]]:
    """(column value, overrides) of each value of an axis."""
    if isinstance(axis, dict):
        return [(label, [f"{k}={yaml_value(v)}" for k, v in (sets or {}).items()]) for label, sets in axis.items()]
    if not axis:
        raise ConfigError(f"grid.{key}: an axis needs at least one value")
    return [(v, [f"{key}={yaml_value(v)}"]) for v in axis]


def seeds(base: Scenario, repeat: int) -> list[Optional[int]]:
    """The seeds of a point's runs: the scenario's own for one run, else ``repeat`` drawn from it."""
    if repeat == 1:
        return [None]
    return [int(x) for x in np.random.default_rng(base.seed).integers(0, 2**31 - 1, size=repeat)]


def points(spec: SweepSpec, base_file: Path) -> list[Point]:
    """Every run of the sweep, in grid order (the last axis varies fastest, then the seed)."""
    axes = [_axis_settings(k, a) for k, a in spec.grid.items()]
    out = []
    for combo in itertools.product(*axes):
        values = dict(zip(spec.grid, (value for value, _ in combo)))
        overrides = spec.overrides + [o for _, sets in combo for o in sets]
        where = ", ".join(f"{k}={v}" for k, v in values.items())
        try:
            first = load_scenario(base_file, overrides)
            for seed in seeds(first, spec.repeat):
                s = first if seed is None else load_scenario(base_file, overrides + [f"seed={seed}"])
                out.append(Point(values, s))
        except ConfigError as err:
            raise ConfigError(f"sweep {spec.name}, point {where}: {err}") from None
    return out
