"""Message codecs, chosen by name in the scenario's ``codec`` section."""

from __future__ import annotations

from agents.codecs.base import Codec, CodecError
from agents.codecs.identity import IdentityCodec
from agents.settings import Bounds, CodecSettings


def make_codec(settings: CodecSettings, horizon: int, bounds: Bounds) -> Codec:
    """The codec a scenario asks for."""
    if settings.name == "identity":
        return IdentityCodec(horizon, settings.dtype)
    raise CodecError(f"codec.name: {settings.name!r} is not available yet")


__all__ = ["Codec", "CodecError", "IdentityCodec", "make_codec"]
