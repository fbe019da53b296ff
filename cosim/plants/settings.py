"""Validated plant settings: the exact unicycle (test oracle) or a plant FMU."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class ExactPlantSettings(BaseModel):
    """Closed-form zero-order-hold unicycle, exact to rounding."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    model: Literal["exact_unicycle"] = "exact_unicycle"
