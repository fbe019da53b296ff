"""The plant interface the engines step: N robots under zero-order-hold inputs."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from dmpc.errors import RunError


class PlantError(RunError):
    """The plant failed (an FMU call returned an error, a model diverged)."""


class Plant(Protocol):
    """N robots; time is k·δt, never an accumulated float."""

    n: int
    dt: float

    def reset(self) -> np.ndarray:
        """Initialise at the configured initial poses; return the poses z(0), (N, 3)."""

    def step(self, k: int, inputs: np.ndarray) -> np.ndarray:
        """Hold inputs (N, 2) = (v, ω) over [kδt, (k+1)δt]; return the poses at k+1, (N, 3)."""

    def close(self) -> None:
        """Release resources (FMU instances)."""
