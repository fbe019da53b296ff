"""The autoencoder as a plain torch module, built from the one spec :class:`agents.codecs.autoencoder.Architecture`.

The same layers, activations and zero-exact correction the numpy codec runs on
the robots, as ``torch.nn.Linear`` layers trained with autograd. The module works
in normalised units x = (u - mid)/half (:func:`agents.codecs.modelfile.bounds_scaling`);
:meth:`TorchAutoencoder.encode`/:meth:`TorchAutoencoder.decode` add the scaling
for physical units, so a module loaded from a model file is the reference the
numpy codec is checked against (``tests/test_training.py``) and the "torch
module call" baseline of ``benchmarks/bench_codec.py``. Training with autograd
rather than a hand-written backward pass: ``benchmarks/bench_training.py``
measures both (docs/training.md).
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np
import torch

from agents.codecs.autoencoder import Architecture
from agents.codecs.modelfile import bounds_scaling

#: activation names of the spec -> torch functions (leaky ReLU: torch's default slope 0.01,
#: the numpy codec's too)
_ACTIVATIONS = {"tanh": torch.tanh, "sigmoid": torch.sigmoid, "relu": torch.relu,
                "leaky_relu": torch.nn.functional.leaky_relu, "linear": None}


class TorchAutoencoder(torch.nn.Module):
    """E and D of ``arch`` as torch layers; zero-exact models use E₀(x) = E(x) - E(x₀), D₀(c) = D(c + E(x₀)) - D(E(x₀)).

    ``seed`` draws torch's default ``nn.Linear`` initialisation (paper: "the default
    behavior in PyTorch").
    """

    def __init__(self, arch: Architecture, lower: np.ndarray, upper: np.ndarray, seed: int = 0,
                 dtype: torch.dtype = torch.float32):
        super().__init__()
        self.arch = arch
        torch.manual_seed(seed)
        s = arch.sizes
        self.layers = torch.nn.ModuleList(torch.nn.Linear(a, b, dtype=dtype) for a, b in zip(s[:-1], s[1:]))
        self.acts = [_ACTIVATIONS[a] for a in arch.activations()]
        mid, half = bounds_scaling(lower, upper, arch.inputs // 2)
        self.register_buffer("u_mid", torch.tensor(mid, dtype=dtype))
        self.register_buffer("u_half", torch.tensor(half, dtype=dtype))
        self.register_buffer("x0", -self.u_mid / self.u_half)  # the all-zero trajectory, normalised

    @classmethod
    def from_model(cls, card: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                   dtype: torch.dtype = torch.float64) -> "TorchAutoencoder":
        """The module of a model file (card and weights as :func:`agents.codecs.modelfile.read_model` gives them)."""
        from pathlib import Path

        norm = card["normalisation"]
        net = cls(Architecture.from_card(card, Path(str(card.get("name", "model")))),
                  np.asarray(norm["lower"], float), np.asarray(norm["upper"], float), dtype=dtype)
        with torch.no_grad():
            for l, lin in enumerate(net.layers):
                lin.weight.copy_(torch.from_numpy(np.asarray(arrays[f"W{l}"])))
                lin.bias.copy_(torch.from_numpy(np.asarray(arrays[f"b{l}"])))
        return net

    def _run(self, h: torch.Tensor, layers: range) -> torch.Tensor:
        for l in layers:
            h = self.layers[l](h)
            if self.acts[l] is not None:
                h = self.acts[l](h)
        return h

    def _enc(self, x: torch.Tensor) -> torch.Tensor:
        return self._run(x, range(self.arch.encoder_layers))

    def _dec(self, c: torch.Tensor) -> torch.Tensor:
        return self._run(c, range(self.arch.encoder_layers, len(self.layers)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Reconstruction D₀(E₀(x)) = AE(x) - AE(x₀) (plain: AE(x)) in normalised units, one pass for the batch."""
        if not self.arch.zero_exact:
            return self._dec(self._enc(x))
        y = self._dec(self._enc(torch.cat([x, self.x0.reshape(1, -1)])))
        return y[:-1] - y[-1:]

    def encode(self, u: torch.Tensor) -> torch.Tensor:
        """Code of physical inputs u (..., 2H)."""
        c = self._enc((u - self.u_mid) / self.u_half)
        return c - self._enc(self.x0) if self.arch.zero_exact else c

    def decode(self, c: torch.Tensor) -> torch.Tensor:
        """Physical reconstruction (..., 2H) of codes c."""
        if self.arch.zero_exact:
            c0 = self._enc(self.x0)
            y = self._dec(c + c0) - self._dec(c0)
        else:
            y = self._dec(c)
        return self.u_mid + self.u_half * y

    def arrays(self) -> dict[str, np.ndarray]:
        """Weights as float64 numpy arrays W{l} (out, in), b{l} (out,) for the model file."""
        out: dict[str, np.ndarray] = {}
        for l, lin in enumerate(self.layers):
            out[f"W{l}"] = lin.weight.detach().double().numpy().copy()
            out[f"b{l}"] = lin.bias.detach().double().numpy().copy()
        return out


def set_threads(threads: Optional[int]) -> None:
    """Intra-op threads (default 1: the project's two cores are shared)."""
    torch.set_num_threads(max(1, threads or 1))
