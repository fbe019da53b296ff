"""Plants the engines can step, chosen by the scenario's ``plant`` section."""

from __future__ import annotations

import numpy as np

from cosim.plants.base import Plant, PlantError
from cosim.plants.exact import ExactUnicyclePlant
from cosim.plants.settings import ExactPlantSettings, FmuPlantSettings


def make_plant(settings, initial: np.ndarray, dt: float) -> Plant:
    """The plant a scenario asks for, at its initial poses.

    An FMU plant is checked against its settings here: a mismatch raises
    :class:`cosim.plants.fmu.FmuMismatchError` (a ConfigError: exit code 2).
    """
    if isinstance(settings, ExactPlantSettings):
        return ExactUnicyclePlant(initial, dt)
    if isinstance(settings, FmuPlantSettings):
        from cosim.plants.fmu import FmuPlant  # late: cosim.plants.fmu imports cosim.config

        return FmuPlant(settings, initial, dt)
    raise PlantError(f"plant: unsupported settings {settings!r}")


__all__ = ["Plant", "PlantError", "ExactUnicyclePlant", "make_plant"]
