"""Message codecs, chosen by name in the scenario's ``codec`` section."""

from __future__ import annotations

import numpy as np

from agents.codecs.autoencoder import AutoencoderCodec
from agents.codecs.base import CODEC_IDS, Codec, CodecError
from agents.codecs.identity import IdentityCodec
from agents.codecs.modelfile import ModelFileError
from agents.codecs.pca import PCACodec
from agents.codecs.quantize import UniformQuantizer
from agents.settings import Bounds, CodecSettings


def make_codec(settings: CodecSettings, horizon: int, bounds: Bounds) -> Codec:
    """The codec a scenario asks for; ``settings.model`` is the path of its model card (the scenario
    loader fills in the shipped default)."""
    lower = np.array([bounds.v[0], bounds.omega[0]])
    upper = np.array([bounds.v[1], bounds.omega[1]])
    if settings.name in ("autoencoder", "pca") and settings.model is None:
        raise ModelFileError(f"codec.model: the {settings.name} codec needs a model card")
    if settings.name == "identity":
        return IdentityCodec(horizon, settings.dtype)
    if settings.name == "autoencoder":
        return AutoencoderCodec.from_file(settings.model, horizon, lower, upper, settings.dtype,
                                          settings.code_length)
    if settings.name == "pca":
        return PCACodec.from_file(settings.model, horizon, lower, upper, settings.code_length,
                                  settings.dtype)
    if settings.name == "quantize":
        return UniformQuantizer(horizon, lower, upper, settings.bits)
    raise CodecError(f"codec.name: {settings.name!r} is not available")


__all__ = ["CODEC_IDS", "Codec", "CodecError", "ModelFileError", "IdentityCodec", "AutoencoderCodec", "PCACodec",
           "UniformQuantizer", "make_codec"]
