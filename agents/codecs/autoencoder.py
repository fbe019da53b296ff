"""The learned autoencoder codec (paper section 4), inference in numpy only.

Encoder and decoder are small MLPs trained by :mod:`training` on recorded
candidates normalised by the input bounds, x = (u - mid)/half ∈ [-1, 1]^{2H}.
Layer l computes a_l(W_l h + b_l); the normalisation is folded into the first
encoder and the last decoder layer at load time, so a message costs six small
matrix-vector products.

*Zero-exact* models (card ``zero_exact: true``) use the corrected pair
E₀(u) = E(u) - E(0), D₀(c) = D(c + E(0)) - D(E(0)): the all-zero trajectory has
the all-zero code, representable in every wire dtype, and decodes to exactly
zero. The correction is part of training (the loss is taken on D₀(E₀(u))), so it
is the same learned 2H -> code -> 2H autoencoder, with its error vanishing at
u = 0 instead of leaving a fixed offset there (docs/algorithm.md: that offset, amplified
on receive, sets the reduced-communication accuracy floor).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from agents.codecs.base import Codec, CodecError
from agents.codecs.modelfile import ModelFileError, bounds_scaling, check_bounds, field, read_model


def _sigmoid(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    np.multiply(x, 0.5, out=out)
    np.tanh(out, out=out)
    out += 1.0
    out *= 0.5  # = 1/(1+e^-x), without overflow warnings
    return out


def _leaky_relu(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.01 * x, out=out)  # torch's default negative slope 0.01


def _relu(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0, out=out)


def _tanh(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    return np.tanh(x, out=out)


Activation = Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]]
#: activation names of the card -> in-place numpy functions (None: linear)
ACTIVATIONS: dict[str, Activation] = {
    "tanh": _tanh, "sigmoid": _sigmoid, "relu": _relu, "leaky_relu": _leaky_relu, "linear": None,
}

Layer = tuple[np.ndarray, np.ndarray, Activation]


class _MLP:
    """Layers as augmented matrices [W | b] acting on buffers that end in a constant 1.

    A message then costs one matrix-vector product and one in-place activation per
    layer, no allocation but the returned array (always fresh: callers keep
    decoded candidates). The bias enters the dot product's sum instead of a
    separate addition, a difference of rounding only (~1e-16).
    """

    def __init__(self, layers: list[Layer]):
        self.mats = [np.ascontiguousarray(np.column_stack([w, b])) for w, b, _ in layers]
        self.acts = [a for _, _, a in layers]
        self.ins = [np.ones(w.shape[1] + 1) for w, _, _ in layers]  # input of layer l, with the trailing 1
        self.views = [x[:-1] for x in self.ins]

    def __call__(self, x: np.ndarray, shift: Optional[np.ndarray] = None) -> np.ndarray:
        """Output for input x (+ shift, added straight into the input buffer)."""
        if shift is None:
            np.copyto(self.views[0], x)
        else:
            np.add(x, shift, out=self.views[0])
        last = len(self.mats) - 1
        for l in range(last):
            out = self.views[l + 1]
            np.dot(self.mats[l], self.ins[l], out=out)
            if self.acts[l] is not None:
                self.acts[l](out, out)
        y = self.mats[last] @ self.ins[last]
        return y if self.acts[last] is None else self.acts[last](y, y)


class AutoencoderCodec(Codec):
    """Code = encoder(u), reconstruction = decoder(code); weights from a model card."""

    family = "autoencoder"

    def __init__(self, card: dict[str, Any], arrays: dict[str, np.ndarray], path: Path,
                 horizon: int, lower: np.ndarray, upper: np.ndarray, dtype: str = "float64"):
        self.card, self.path, self.horizon = card, path, horizon
        self.wire_dtype = np.dtype(dtype)
        if self.wire_dtype.kind != "f":
            raise CodecError(f"codec.dtype: the autoencoder sends real values, not {dtype!r}")
        layers, n_enc = _check_layers(card, arrays, path, 2 * horizon)
        check_bounds(card, path, lower, upper)
        self.code_length = int(layers[n_enc - 1][0].shape[0])
        mid, half = bounds_scaling(lower, upper, horizon)
        # fold x = (u - mid)/half into the first layer and u = mid + half*y into the last
        w0, b0, a0 = layers[0]
        layers[0] = (w0 / half, b0 - (w0 / half) @ mid, a0)
        wl, bl, al = layers[-1]
        layers[-1] = (wl * half[:, None], bl * half + mid, al)
        self._enc = _MLP(layers[:n_enc])
        self._dec = _MLP(layers[n_enc:])
        self.zero_exact = bool(card.get("zero_exact", False))
        self._c0 = np.zeros(self.code_length)
        self._d0 = np.zeros(2 * horizon)
        if self.zero_exact:  # computed by the same code path as every message, so E₀(0) == 0 exactly
            self._c0 = self._enc(np.zeros(2 * horizon))
            self._d0 = self._dec(self._c0)
        digest = str(card["weights_sha256"])[:10]
        self._id = f"autoencoder{self.code_length}/{digest}/{self.wire_dtype.name}"

    @classmethod
    def from_file(cls, path: str | Path, horizon: int, lower: np.ndarray, upper: np.ndarray,
                  dtype: str = "float64", code_length: Optional[int] = None) -> "AutoencoderCodec":
        path = Path(path)
        card, arrays = read_model(path, "autoencoder")
        codec = cls(card, arrays, path, horizon, np.asarray(lower), np.asarray(upper), dtype)
        if code_length is not None and code_length != codec.code_length:
            raise ModelFileError(
                f"{path}: codec.code_length={code_length} but this model's code has {codec.code_length} values"
            )
        return codec

    @property
    def id(self) -> str:
        return self._id

    def encode(self, u: np.ndarray) -> np.ndarray:
        c = self._enc(np.asarray(u, dtype=float).reshape(-1))
        if self.zero_exact:
            c -= self._c0
        return c

    def decode(self, code: np.ndarray) -> np.ndarray:
        c = np.asarray(code, dtype=float)
        out = self._dec(c, self._c0 if self.zero_exact else None)  # never writes into its input
        if self.zero_exact:
            out -= self._d0
        return out.reshape(self.horizon, 2)


def _check_layers(card: dict[str, Any], arrays: dict[str, np.ndarray], path: Path,
                  n_in: int) -> tuple[list[Layer], int]:
    """Layers (W, b, activation) as the card describes them, each shape checked."""
    specs = field(card, "architecture.layers", path)
    n_enc = field(card, "architecture.encoder_layers", path)
    if not isinstance(specs, list) or len(specs) < 2 or not isinstance(n_enc, int) or not 0 < n_enc < len(specs):
        raise ModelFileError(f"{path}: architecture.layers/encoder_layers do not describe an encoder and a decoder")
    expected = {f"W{l}" for l in range(len(specs))} | {f"b{l}" for l in range(len(specs))}
    if set(arrays) != expected:
        raise ModelFileError(f"{path}: weights hold {sorted(arrays)}, the card's {len(specs)} layers need "
                             f"{sorted(expected)}")
    layers: list[Layer] = []
    width = n_in
    for l, spec in enumerate(specs):
        act_name = spec.get("activation") if isinstance(spec, dict) else None
        if act_name not in ACTIVATIONS:
            raise ModelFileError(f"{path}: architecture.layers[{l}].activation {act_name!r} is not one of "
                                 f"{sorted(ACTIVATIONS)}")
        w, b = arrays[f"W{l}"], arrays[f"b{l}"]
        n_out = spec.get("out")
        if l == 0 and spec.get("in") != n_in:
            raise ModelFileError(f"{path}: the model takes {spec.get('in')} inputs, the scenario's candidates "
                                 f"have {n_in} (2H with H={n_in // 2})")
        if spec.get("in") != width or w.shape != (n_out, width) or b.shape != (n_out,):
            raise ModelFileError(
                f"{path}: layer {l} has W{w.shape}, b{b.shape}; the card says {spec.get('in')}->{n_out} and "
                f"the previous layer gives {width} inputs"
            )
        layers.append((np.array(w, dtype=float), np.array(b, dtype=float), ACTIVATIONS[act_name]))
        width = n_out
    if width != n_in:
        raise ModelFileError(f"{path}: the decoder outputs {width} values, the scenario's candidates have "
                             f"{n_in} (2H with H={n_in // 2})")
    return layers, n_enc
