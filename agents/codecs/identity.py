"""Full communication: the candidate itself, 2H values."""

from __future__ import annotations

import numpy as np

from agents.codecs.base import Codec


class IdentityCodec(Codec):
    """u (H x 2) sent as is; with float64 the reconstruction is exact (full communication)."""

    family = "identity"

    def __init__(self, horizon: int, dtype: str = "float64"):
        self.horizon = horizon
        self.code_length = 2 * horizon
        self.wire_dtype = np.dtype(dtype)
        self._id = f"identity/{self.wire_dtype.name}"

    @property
    def id(self) -> str:
        return self._id

    @property
    def exact(self) -> bool:
        return self.wire_dtype == np.float64  # the bytes of the float64 values themselves

    def pack(self, u: np.ndarray) -> bytes:
        """The wire bytes of u itself: one cast (a no-op for float64) instead of encode's and the wire's."""
        return np.asarray(u, dtype=self.wire_dtype).tobytes()

    def encode(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=float).reshape(-1)

    def decode(self, code: np.ndarray) -> np.ndarray:
        return np.asarray(code, dtype=float).reshape(self.horizon, 2)
