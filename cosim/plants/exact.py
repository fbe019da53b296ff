"""The exact zero-order-hold unicycle: the closed-form solution of eq. 1, a test oracle."""

from __future__ import annotations

import numpy as np


def unicycle_zoh(z: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """Poses after holding (v, ω) for dt, exactly: (N, 3), (N, 2) -> (N, 3).

    x' = x + v·dt·cos(θ + ωdt/2)·sinc(ωdt/2), likewise y with sin; written with
    sinc so ω -> 0 needs no special case.
    """
    z = np.asarray(z, dtype=float)
    v, w = u[:, 0], u[:, 1]
    half = 0.5 * w * dt
    chord = v * dt * np.sinc(half / np.pi)  # np.sinc(x) = sin(πx)/(πx)
    mid = z[:, 2] + half
    out = np.empty_like(z)  # filled column by column: np.column_stack's checks were a tenth of a fast closed loop
    out[:, 0] = z[:, 0] + chord * np.cos(mid)
    out[:, 1] = z[:, 1] + chord * np.sin(mid)
    out[:, 2] = z[:, 2] + w * dt
    return out


class ExactUnicyclePlant:
    """N kinematic unicycles integrated in closed form."""

    def __init__(self, initial: np.ndarray, dt: float):
        self.initial = np.array(initial, dtype=float)
        self.n, self.dt = len(self.initial), dt
        self.z = self.initial.copy()

    def reset(self) -> np.ndarray:
        self.z = self.initial.copy()
        return self.z.copy()

    def step(self, k: int, inputs: np.ndarray) -> np.ndarray:
        self.z = unicycle_zoh(self.z, np.asarray(inputs, dtype=float), self.dt)
        return self.z.copy()

    def close(self) -> None:
        pass
