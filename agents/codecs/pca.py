"""PCA: the linear baseline the paper does not have, fitted on the autoencoder's data.

In the normalised space x = (u - mid)/half the model stores the principal
directions V (rows, by decreasing singular value) and a mean μ; a code of length
k is c = V_k (x - μ) and the reconstruction x̂ = μ + V_kᵀ c, the best rank-k
linear map in the mean-squared sense. The shipped fit is *uncentred* (μ = 0),
so the all-zero trajectory decodes to exactly zero, like the zero-exact
autoencoder. One file serves every code length: ``codec.code_length`` picks k.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import numpy as np

from agents.codecs.base import Codec, CodecError
from agents.codecs.modelfile import ModelFileError, bounds_scaling, check_bounds, read_model

DEFAULT_CODE_LENGTH = 10


class PCACodec(Codec):
    """Projection onto the first k principal directions of the training candidates."""

    family = "pca"

    def __init__(self, card: dict[str, Any], arrays: dict[str, np.ndarray], path: Path, horizon: int,
                 lower: np.ndarray, upper: np.ndarray, code_length: int, dtype: str = "float64"):
        self.card, self.path, self.horizon = card, path, horizon
        self.wire_dtype = np.dtype(dtype)
        if self.wire_dtype.kind != "f":
            raise CodecError(f"codec.dtype: PCA sends real values, not {dtype!r}")
        n = 2 * horizon
        comps, mean = arrays.get("components"), arrays.get("mean")
        if comps is None or mean is None or comps.ndim != 2 or comps.shape[1] != n or mean.shape != (n,):
            shapes = {k: v.shape for k, v in arrays.items()}
            raise ModelFileError(f"{path}: needs components (r, {n}) and mean ({n},) for H={horizon}; "
                                 f"the weights hold {shapes}")
        if not 1 <= code_length <= comps.shape[0]:
            raise ModelFileError(f"{path}: codec.code_length={code_length} but the model has "
                                 f"{comps.shape[0]} components")
        check_bounds(card, path, lower, upper)
        self.code_length = code_length
        mid, half = bounds_scaling(lower, upper, horizon)
        v = comps[:code_length]
        # c = V (u - mid)/half - V μ ;  u = mid + half (μ + Vᵀ c)
        self._enc_w = np.ascontiguousarray(v / half)
        self._enc_b = self._enc_w @ mid + v @ mean
        self._dec_w = np.ascontiguousarray(v.T * half[:, None])
        self._dec_b = mid + half * mean
        digest = str(card["weights_sha256"])[:10]
        self._id = f"pca{code_length}/{digest}/{self.wire_dtype.name}"

    @classmethod
    def from_file(cls, path: str | Path, horizon: int, lower: np.ndarray, upper: np.ndarray,
                  code_length: Optional[int] = None, dtype: str = "float64") -> "PCACodec":
        path = Path(path)
        card, arrays = read_model(path, "pca")
        k = DEFAULT_CODE_LENGTH if code_length is None else code_length
        return cls(card, arrays, path, horizon, np.asarray(lower), np.asarray(upper), k, dtype)

    @property
    def id(self) -> str:
        return self._id

    def encode(self, u: np.ndarray) -> np.ndarray:
        c = self._enc_w @ np.asarray(u, dtype=float).reshape(-1)
        c -= self._enc_b
        return c

    def decode(self, code: np.ndarray) -> np.ndarray:
        out = self._dec_w @ np.asarray(code, dtype=float)
        out += self._dec_b
        return out.reshape(self.horizon, 2)
