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
    return np.column_stack([z[:, 0] + chord * np.cos(mid), z[:, 1] + chord * np.sin(mid), z[:, 2] + w * dt])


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
