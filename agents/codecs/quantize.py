"""Uniform scalar quantisation of every input value: the no-learning baseline.

A mid-tread quantiser per channel: with b bits and L = 2^(b-1) - 1, the step is
s = max(|lower|, upper)/L and u ↦ q = round(u/s) ∈ [-L, L], so zero is a level
(a converged candidate is sent exactly) and the error of a value within the
bounds is at most s/2. The 2H levels travel bit-packed: ⌈2H·b/8⌉ bytes.
"""

from __future__ import annotations

import math

import numpy as np

from agents.codecs.base import Codec, CodecError


class UniformQuantizer(Codec):
    """Each of the 2H values quantised to ``bits`` bits over the input bounds."""

    family = "quantize"

    def __init__(self, horizon: int, lower: np.ndarray, upper: np.ndarray, bits: int = 8):
        if not 2 <= bits <= 16:
            raise CodecError(f"codec.bits must be within 2..16, got {bits}")
        self.horizon, self.bits = horizon, bits
        self.code_length = 2 * horizon
        self.wire_dtype = np.dtype(np.uint8)  # bytes of the packed bit stream
        self.levels = 2 ** (bits - 1) - 1  # L
        lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.step = np.tile(np.maximum(-lower, upper) / self.levels, horizon)  # s per value
        self._lo = np.tile(lower, horizon)
        self._hi = np.tile(upper, horizon)
        self._weights = (1 << np.arange(bits)).astype(np.int64)
        self._id = f"quantize/{bits}bit"

    @property
    def id(self) -> str:
        return self._id

    @property
    def wire_name(self) -> str:
        return "quantize/bits"  # bit-packed: the wire dtype is bytes, the bits are in the id

    @property
    def payload_bytes(self) -> int:
        return math.ceil(self.code_length * self.bits / 8)

    def encode(self, u: np.ndarray) -> np.ndarray:
        """Signed levels q ∈ [-L, L] (as float64, like every code)."""
        x = np.clip(np.asarray(u, dtype=float).reshape(-1), self._lo, self._hi)
        return np.clip(np.rint(x / self.step), -self.levels, self.levels)

    def decode(self, code: np.ndarray) -> np.ndarray:
        return (np.asarray(code, dtype=float) * self.step).reshape(self.horizon, 2)

    def code_to_bytes(self, code: np.ndarray) -> bytes:
        q = (np.asarray(code).astype(np.int64) + self.levels)[:, None]  # 0 .. 2L, fits b bits
        bits = ((q >> np.arange(self.bits)) & 1).astype(np.uint8)
        return np.packbits(bits.ravel(), bitorder="little").tobytes()

    def bytes_to_code(self, data: bytes) -> np.ndarray:
        bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8), count=self.code_length * self.bits,
                             bitorder="little").reshape(self.code_length, self.bits)
        q = bits.astype(np.int64) @ self._weights
        if q.max() > 2 * self.levels:
            raise CodecError(f"code holds level {int(q.max())}, above {2 * self.levels} for {self.bits} bits")
        return (q - self.levels).astype(float)
