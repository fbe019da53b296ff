"""The codec interface: what an agent does to its candidate before sending and after receiving."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
from dmpc.errors import InvalidInput


class CodecError(InvalidInput, ValueError):
    """A message cannot be decoded: wrong codec id, wrong length, non-finite values."""


class Codec(ABC):
    """Maps a candidate input trajectory u (H x 2) to a code and back.

    ``encode``/``decode`` work in float64; ``pack``/``unpack`` add the cast to the
    wire dtype, so the bytes on the wire are ``code_length * wire_dtype.itemsize``.
    ``id`` travels in every candidate message: a receiver refuses any other.
    """

    #: wire dtype of the code (float64, float32 or float16 for real-valued codes)
    wire_dtype: np.dtype
    #: number of values in a code
    code_length: int
    horizon: int

    @property
    @abstractmethod
    def id(self) -> str:
        """Identifier of this codec and its parameters, e.g. ``identity/float64``."""

    @abstractmethod
    def encode(self, u: np.ndarray) -> np.ndarray:
        """Code (code_length,) of a candidate u (H, 2)."""

    @abstractmethod
    def decode(self, code: np.ndarray) -> np.ndarray:
        """Reconstruction (H, 2) of a code (code_length,)."""

    @property
    def payload_bytes(self) -> int:
        return self.code_length * self.wire_dtype.itemsize

    def pack(self, u: np.ndarray) -> bytes:
        """Wire bytes of the code of u."""
        return self.code_to_bytes(self.encode(u))

    def code_to_bytes(self, code: np.ndarray) -> bytes:
        """The wire form of a code: a cast to the wire dtype (codecs with bit packing override)."""
        return np.asarray(code).astype(self.wire_dtype).tobytes()

    def bytes_to_code(self, data: bytes) -> np.ndarray:
        """Inverse of :meth:`code_to_bytes`, as float64 values (length already checked)."""
        return np.frombuffer(data, dtype=self.wire_dtype).astype(float)

    def unpack(self, codec_id: str, data: bytes) -> np.ndarray:
        """Decoded candidate (H, 2) from a message, or :class:`CodecError` naming the problem."""
        if codec_id != self.id:
            raise CodecError(f"codec id {codec_id!r} is not this agent's codec {self.id!r}")
        if len(data) != self.payload_bytes:
            raise CodecError(f"code has {len(data)} bytes, codec {self.id!r} expects {self.payload_bytes}")
        code = self.bytes_to_code(data)
        # a finite sum proves every value finite (inf and nan propagate); an
        # overflowing sum means values near 1e308, which no bounded input code has
        if not math.isfinite(code.sum()):
            raise CodecError("code contains non-finite or absurdly large values")
        return self.decode(code)
