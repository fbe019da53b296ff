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

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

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


#: activations a hidden layer may have (the paper's search table: sigmoid, ReLU, leaky ReLU, tanh)
HIDDEN_ACTIVATIONS = ("tanh", "sigmoid", "relu", "leaky_relu")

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


@dataclass(frozen=True)
class Architecture:
    """The one description of the autoencoder, for numpy inference here and torch training (:mod:`training.mlp`).

    Layer sizes 2H - encoder... - code - decoder... - 2H (paper: 40-30-25-10 | 10-20-35-40); every
    hidden layer has ``activation``, the code layer and the output layer are linear (paper: "the
    last layer applies a linear activation function in all cases"). ``zero_exact`` selects the
    corrected pair E₀, D₀ of the module docstring.
    """

    encoder: tuple[int, ...] = (30, 25)
    code_length: int = 10
    decoder: tuple[int, ...] = (20, 35)
    activation: str = "tanh"
    inputs: int = 40
    zero_exact: bool = False

    def __post_init__(self) -> None:
        if self.activation not in HIDDEN_ACTIVATIONS:
            raise ValueError(f"activation must be one of {HIDDEN_ACTIVATIONS}, got {self.activation!r}")

    @property
    def sizes(self) -> list[int]:
        return [self.inputs, *self.encoder, self.code_length, *self.decoder, self.inputs]

    @property
    def encoder_layers(self) -> int:
        return len(self.encoder) + 1

    def activations(self) -> list[str]:
        """Per layer; the code layer and the output layer are linear."""
        n = len(self.sizes) - 1
        return ["linear" if l in (self.encoder_layers - 1, n - 1) else self.activation for l in range(n)]

    def card(self) -> dict[str, Any]:
        """The ``architecture`` section of the model card (``zero_exact`` is a top-level card field)."""
        s = self.sizes
        fields = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items() if k != "zero_exact"}
        return {
            **fields,
            "encoder_layers": self.encoder_layers,
            "layers": [{"in": s[l], "out": s[l + 1], "activation": a} for l, a in enumerate(self.activations())],
            "summary": "-".join(map(str, s[: self.encoder_layers + 1])) + " | "
            + "-".join(map(str, s[self.encoder_layers:])),
        }

    @classmethod
    def from_card(cls, card: Mapping[str, Any], path: Path) -> "Architecture":
        """The architecture a model card's ``architecture.layers`` describe, or :class:`ModelFileError`."""
        specs = field(card, "architecture.layers", path)
        n_enc = field(card, "architecture.encoder_layers", path)
        if not isinstance(specs, list) or len(specs) < 2 or not isinstance(n_enc, int) or not 0 < n_enc < len(specs):
            raise ModelFileError(f"{path}: architecture.layers/encoder_layers do not describe an encoder and a decoder")
        specs = [s if isinstance(s, dict) else {} for s in specs]
        for l, spec in enumerate(specs):
            if spec.get("activation") not in ACTIVATIONS:
                raise ModelFileError(f"{path}: architecture.layers[{l}].activation {spec.get('activation')!r} is "
                                     f"not one of {sorted(ACTIVATIONS)}")
            if l and spec.get("in") != specs[l - 1].get("out"):
                raise ModelFileError(f"{path}: layer {l}: the card says {spec.get('in')}->{spec.get('out')} but "
                                     f"the previous layer gives {specs[l - 1].get('out')} inputs")
        sizes = [specs[0].get("in")] + [s.get("out") for s in specs]
        if not all(isinstance(n, int) and n > 0 for n in sizes):
            raise ModelFileError(f"{path}: architecture.layers sizes {sizes} are not positive integers")
        hidden = {s["activation"] for l, s in enumerate(specs) if l not in (n_enc - 1, len(specs) - 1)}
        try:
            arch = cls(tuple(sizes[1:n_enc]), sizes[n_enc], tuple(sizes[n_enc + 1:-1]),
                       hidden.pop() if len(hidden) == 1 else "", sizes[0], bool(card.get("zero_exact", False)))
        except ValueError:
            arch = None
        if arch is None or arch.activations() != [s["activation"] for s in specs] or sizes[-1] != sizes[0]:
            raise ModelFileError(
                f"{path}: architecture.layers {sizes} with activations {[s['activation'] for s in specs]} is not an "
                "autoencoder of this codec: 2H in and out, one hidden activation, linear code and output layers"
            )
        return arch


class AutoencoderCodec(Codec):
    """Code = encoder(u), reconstruction = decoder(code); weights from a model card."""

    family = "autoencoder"

    def __init__(self, card: dict[str, Any], arrays: dict[str, np.ndarray], path: Path,
                 horizon: int, lower: np.ndarray, upper: np.ndarray, dtype: str = "float64"):
        self.card, self.path, self.horizon = card, path, horizon
        self.wire_dtype = np.dtype(dtype)
        if self.wire_dtype.kind != "f":
            raise CodecError(f"codec.dtype: the autoencoder sends real values, not {dtype!r}")
        self.arch = Architecture.from_card(card, path)
        layers = _layers(self.arch, arrays, path, 2 * horizon)
        n_enc = self.arch.encoder_layers
        check_bounds(card, path, lower, upper)
        self.code_length = self.arch.code_length
        mid, half = bounds_scaling(lower, upper, horizon)
        # fold x = (u - mid)/half into the first layer and u = mid + half*y into the last
        w0, b0, a0 = layers[0]
        layers[0] = (w0 / half, b0 - (w0 / half) @ mid, a0)
        wl, bl, al = layers[-1]
        layers[-1] = (wl * half[:, None], bl * half + mid, al)
        self._enc = _MLP(layers[:n_enc])
        self._dec = _MLP(layers[n_enc:])
        self.zero_exact = self.arch.zero_exact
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


def _layers(arch: Architecture, arrays: dict[str, np.ndarray], path: Path, n_in: int) -> list[Layer]:
    """Layers (W, b, activation) of ``arch`` from the weights, each shape checked."""
    if arch.inputs != n_in:
        raise ModelFileError(f"{path}: the model takes {arch.inputs} inputs, the scenario's candidates have "
                             f"{n_in} (2H with H={n_in // 2})")
    n = len(arch.sizes) - 1
    expected = {f"W{l}" for l in range(n)} | {f"b{l}" for l in range(n)}
    if set(arrays) != expected:
        raise ModelFileError(f"{path}: weights hold {sorted(arrays)}, the card's {n} layers need {sorted(expected)}")
    layers: list[Layer] = []
    for l, act in enumerate(arch.activations()):
        w, b = arrays[f"W{l}"], arrays[f"b{l}"]
        shape = (arch.sizes[l + 1], arch.sizes[l])
        if w.shape != shape or b.shape != shape[:1]:
            raise ModelFileError(f"{path}: layer {l} has W{w.shape}, b{b.shape}; the card's architecture "
                                 f"needs W{shape}, b{shape[:1]}")
        layers.append((np.array(w, dtype=float), np.array(b, dtype=float), ACTIVATIONS[act]))
    return layers
