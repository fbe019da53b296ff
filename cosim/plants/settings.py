"""Validated plant settings: the exact unicycle (test oracle) or a plant FMU.

A scenario's ``plant`` section is one of

    plant: {model: exact_unicycle}                   # closed-form ZOH unicycle

    plant:
      fmu: DiffDriveRobot.fmu                       # FMI 2.0 or 3.0 Co-Simulation
      inputs: {v: v_d, omega: omega_d}              # FMU variable names
      outputs: {x: x, y: y, theta: theta}
      initial_pose: {x: x0, y: y0, theta: theta0}   # parameters set before initialisation
      parameters: {}                                # further start values by name

told apart by the ``fmu`` key (:func:`plant_kind`). The loader
(:func:`cosim.config.resolve_paths`) turns ``fmu`` into an absolute path; whether
the FMU exists and fits is checked when the plant is made (:mod:`cosim.plants.fmu`),
not here, so a scenario can be validated before ``make fmus`` has run.
"""

from __future__ import annotations

from typing import Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, field_validator

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ExactPlantSettings(BaseModel):
    """Closed-form zero-order-hold unicycle, exact to rounding."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    model: Literal["exact_unicycle"] = "exact_unicycle"


class FmuInputs(BaseModel):
    """FMU input variables receiving the robot's commanded (v, ω)."""

    model_config = _STRICT
    v: str = Field("v_d", min_length=1, description="input for the linear speed v in m/s")
    omega: str = Field("omega_d", min_length=1, description="input for the angular speed ω in rad/s")


class FmuOutputs(BaseModel):
    """FMU outputs read after every step as the robot's pose (x, y, θ)."""

    model_config = _STRICT
    x: str = Field("x", min_length=1, description="output x position in m")
    y: str = Field("y", min_length=1, description="output y position in m")
    theta: str = Field("theta", min_length=1, description="output heading θ in rad (never wrapped)")


class FmuInitialPose(BaseModel):
    """FMU parameters that take the robot's initial pose, set before initialisation."""

    model_config = _STRICT
    x: str = Field("x0", min_length=1, description="parameter for the initial x")
    y: str = Field("y0", min_length=1, description="parameter for the initial y")
    theta: str = Field("theta0", min_length=1, description="parameter for the initial θ")


#: the kinematic plant FMU built by ``make fmus``: the default plant of every scenario
DEFAULT_FMU = "Unicycle.fmu"


class FmuPlantSettings(BaseModel):
    """A plant FMU stepped by the co-simulation master, one instance per robot."""

    model_config = _STRICT
    fmu: str = Field(min_length=1, description="a shipped plant's build (Unicycle.fmu, fmi3/Unicycle.fmu, "
                                                "DiffDriveRobot.fmu, ...) or the path of a .fmu, relative to "
                                                "the working directory")
    inputs: FmuInputs = FmuInputs()
    outputs: FmuOutputs = FmuOutputs()
    initial_pose: FmuInitialPose = FmuInitialPose()
    parameters: dict[str, Union[StrictBool, StrictInt, float]] = Field(
        default_factory=dict, description="further parameter start values by FMU variable name")

    @field_validator("fmu")
    @classmethod
    def _is_fmu(cls, v: str) -> str:
        if not v.lower().endswith(".fmu"):
            raise ValueError(f"must name a .fmu file (got {v!r})")
        return v


def plant_kind(v: Any) -> str:
    """Discriminator of the plant union: ``fmu`` when the section has an ``fmu`` key."""
    if isinstance(v, FmuPlantSettings) or (isinstance(v, dict) and "fmu" in v):
        return "fmu"
    return "exact_unicycle"
