"""Validated network profiles (``configs/networks/*.yaml`` or inline in a scenario)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class NetworkProfile(BaseModel):
    """How the emulated network treats every message (ideal: lossless, no delay)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = Field("ideal", description="profile name, for reports")
