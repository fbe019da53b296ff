"""The codec interface: what an agent does to its candidate before sending and after receiving."""

from __future__ import annotations

import math
import zlib
from abc import ABC, abstractmethod

import numpy as np

from dmpc.errors import InvalidInput


class CodecError(InvalidInput, ValueError):
    """A message cannot be decoded: wrong codec id, wrong length, non-finite values."""


#: the codec id on the wire (``Candidate.codec``, one octet) -> codec family and wire dtype.
#: The one table of these names; netem/messages.idl lists it for programs in other languages.
CODEC_IDS: dict[int, str] = {
    1: "identity/float64",
    2: "identity/float32",
    3: "identity/float16",
    4: "autoencoder/float64",
    5: "autoencoder/float32",
    6: "autoencoder/float16",
    7: "pca/float64",
    8: "pca/float32",
    9: "pca/float16",
    10: "quantize/bits",
}
_WIRE_IDS = {name: i for i, name in CODEC_IDS.items()}


class Codec(ABC):
    """Maps a candidate input trajectory u (H x 2) to a code and back.

    ``encode``/``decode`` work in float64; ``pack``/``unpack`` add the cast to the
    wire dtype, so the bytes on the wire are ``code_length * wire_dtype.itemsize``.
    Every candidate message carries :attr:`wire_id` (family and dtype, one octet)
    and :attr:`fingerprint` (32 bits of :attr:`id`, which names the parameters and
    the weights): a receiver refuses any other.
    """

    #: wire dtype of the code (float64, float32 or float16 for real-valued codes)
    wire_dtype: np.dtype
    #: number of values in a code
    code_length: int
    horizon: int
    #: codec family: identity, autoencoder, pca, quantize
    family: str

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
    def exact(self) -> bool:
        """Whether every candidate decodes to itself bit for bit (full communication)."""
        return False

    @property
    def wire_name(self) -> str:
        """The codec's entry of :data:`CODEC_IDS`: family and wire dtype."""
        return f"{self.family}/{self.wire_dtype.name}"

    @property
    def wire_id(self) -> int:
        return _WIRE_IDS[self.wire_name]

    @property
    def fingerprint(self) -> int:
        """32-bit CRC of :attr:`id`: codes of another model, length or dtype are refused."""
        return zlib.crc32(self.id.encode())

    @property
    def payload_bytes(self) -> int:
        return self.code_length * self.wire_dtype.itemsize

    def _wire(self) -> tuple[int, int, int]:
        """(:attr:`wire_id`, :attr:`fingerprint`, :attr:`payload_bytes`), worked out on the first
        message only: a codec's parameters are fixed when it is built, and rebuilding the names
        from the dtype on every received message was a measurable share of a closed loop."""
        wire = self.__dict__.get("_wire_key")
        if wire is None:
            wire = self.__dict__["_wire_key"] = (self.wire_id, self.fingerprint, self.payload_bytes)
        return wire

    def pack(self, u: np.ndarray) -> bytes:
        """Wire bytes of the code of u."""
        return self.code_to_bytes(self.encode(u))

    def code_to_bytes(self, code: np.ndarray) -> bytes:
        """The wire form of a code: a cast to the wire dtype (codecs with bit packing override)."""
        return np.asarray(code).astype(self.wire_dtype).tobytes()

    def bytes_to_code(self, data: bytes) -> np.ndarray:
        """Inverse of :meth:`code_to_bytes`, as float64 values (length already checked); a float64
        code is a read-only view of ``data``, not a copy."""
        return np.frombuffer(data, dtype=self.wire_dtype).astype(float, copy=False)

    def unpack(self, codec: int, model: int, data: bytes) -> np.ndarray:
        """Decoded candidate (H, 2) from a message's codec id, model fingerprint and code bytes,
        or :class:`CodecError` naming the problem."""
        wire_id, fingerprint, payload_bytes = self._wire()
        if codec != wire_id:
            got = CODEC_IDS.get(codec, f"unknown codec id {codec}")
            raise CodecError(f"codec {got!r} is not this agent's codec {self.wire_name!r}")
        if model != fingerprint:
            raise CodecError(f"model fingerprint {model:08x} is not this agent's {self.id!r} "
                             f"({self.fingerprint:08x})")
        if len(data) != payload_bytes:
            raise CodecError(f"code has {len(data)} bytes, codec {self.id!r} expects {self.payload_bytes}")
        code = self.bytes_to_code(data)
        # a finite sum proves every value finite (inf and nan propagate); an
        # overflowing sum means values near 1e308, which no bounded input code has
        if not math.isfinite(np.add.reduce(code, None)):  # code.sum() without its Python wrapper
            raise CodecError("code contains non-finite or absurdly large values")
        return self.decode(code)
