"""Validated settings of the controller side: formation task, optimizer, codec, policy.

Each model rejects unknown keys, so a typo in a scenario file is an error that
names the field rather than a silently ignored setting. Defaults are the
paper's values (section 4, "The parameters defined in the following ...").
"""

from __future__ import annotations

import math
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Pose(BaseModel):
    """A planar pose (x, y, θ) in the inertial frame; θ in rad, never wrapped."""

    model_config = _STRICT
    x: float
    y: float
    theta: float


class Bounds(BaseModel):
    """Box input constraints U_i = [v_min, v_max] x [ω_min, ω_max] (paper section 3.1)."""

    model_config = _STRICT
    v: tuple[float, float] = (-0.4, 0.4)
    omega: tuple[float, float] = (-math.pi / 8, math.pi / 8)

    @field_validator("v", "omega")
    @classmethod
    def _ordered(cls, b: tuple[float, float]) -> tuple[float, float]:
        if not b[0] < 0.0 < b[1]:
            raise ValueError(f"must satisfy lower < 0 < upper (got {list(b)})")
        return b


class Weights(BaseModel):
    """Stage-cost weights: q = (d1, d2, d3) for x^4, y^2, θ^4 terms, r = (r1, r2) for v^4, ω^4."""

    model_config = _STRICT
    q: tuple[float, float, float] = (1.0, 5.0, 0.1)
    r: tuple[float, float] = (0.125, 0.0125)

    @field_validator("q", "r")
    @classmethod
    def _positive(cls, w: tuple[float, ...]) -> tuple[float, ...]:
        if any(not (x > 0.0) for x in w):
            raise ValueError(f"every weight must be > 0 (got {list(w)})")
        return w


class ControllerSettings(BaseModel):
    """Parameters of the distributed optimizer (Algorithm 1) and its prediction model."""

    model_config = _STRICT
    horizon: int = Field(20, ge=1, description="prediction horizon H (steps)")
    dt: float = Field(0.25, gt=0.0, description="sampling time δt in s")
    iterations: int = Field(3, ge=1, description="iterations p̄ per time step")
    alpha_bar: float = Field(0.1, gt=0.0, description="initial Armijo step size ᾱ")
    beta: float = Field(0.5, gt=0.0, lt=1.0, description="backtracking factor β")
    sigma: float = Field(0.5, gt=0.0, lt=1.0, description="Armijo factor σ")
    max_backtracks: int = Field(50, ge=1, description="bound on step-size halvings")
    cost_scale: float = Field(1e7, gt=0.0, description="factor on J inside the solver")
    cost_variant: Literal["next_state", "current_state"] = Field(
        "next_state",
        description="J = Σ l(z_{k+1}, u_k) ('next_state') or Σ l(z_k, u_k) ('current_state')",
    )
    initial_guess_fraction: float = Field(
        0.2, ge=0.0, le=1.0, description="first-step warm start as a fraction of the upper bounds"
    )
    weights: Weights = Weights()
    bounds: Bounds = Bounds()


class FormationSettings(BaseModel):
    """The formation goal: centre pose and each robot's offset in the R frame (eq. 5-6)."""

    model_config = _STRICT
    goal: Pose
    offsets: list[tuple[float, float]] = Field(min_length=2)

    @model_validator(mode="after")
    def _consistent(self) -> "FormationSettings":
        """Consistency condition (eq. 7): the offsets sum to zero."""
        sx = sum(o[0] for o in self.offsets)
        sy = sum(o[1] for o in self.offsets)
        if math.hypot(sx, sy) > 1e-9 * max(1.0, len(self.offsets)):
            raise ValueError(
                f"offsets violate the consistency condition (eq. 7): they sum to "
                f"({sx:.6g}, {sy:.6g}), not (0, 0)"
            )
        return self


CodecName = Literal["identity", "autoencoder", "pca", "quantize"]


class CodecSettings(BaseModel):
    """Which message codec the agents use and how its code travels on the wire."""

    model_config = _STRICT
    name: CodecName = "identity"
    dtype: Literal["float64", "float32", "float16"] = "float64"
    model: Optional[str] = Field(
        None, description="model file (autoencoder/PCA); default: the shipped one"
    )
    code_length: Optional[int] = Field(None, ge=1, description="code length (PCA)")
    bits: int = Field(8, ge=2, le=16, description="bits per value (quantize)")


class PolicySettings(BaseModel):
    """Communication policy (paper section 5.3): wait for messages or keep a deadline."""

    model_config = _STRICT
    name: Literal["wait", "no-wait"] = "wait"
    resend_ms: float = Field(20.0, gt=0.0, description="wait: re-send own message every R ms")
    max_wait_s: float = Field(
        30.0, gt=0.0, description="wait: bound on one iteration's wait before the run fails"
    )
    deadline_s: Optional[float] = Field(
        None, gt=0.0, description="no-wait: per-iteration deadline (default δt/p̄)"
    )
