"""The autoencoder as torch tensors: architecture, a fast training step, and a reference module.

Why a hand-written backward pass: at batch 256 this network is tiny, and on the
project's CPUs torch's autograd + per-tensor Adam cost ~1.1 ms per step, which
makes the paper's 200 epochs over 1.3 M samples take ~20 min. Keeping all
weights in one flat parameter vector and writing the backward pass of the MLP
by hand (a dozen matrix products) halves that. The optimizer is still torch's
Adam (or SGD) on that vector, element-wise identical to per-tensor Adam, and
``tests/test_training.py`` checks the gradient against autograd.

Layer l computes h_{l+1} = a_l(W_l h_l + b_l); the encoder's last layer (the code)
and the decoder's last layer are linear (paper: "the last layer applies a linear
activation function in all cases").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Optional

import numpy as np
import torch

ACTIVATIONS = ("tanh", "sigmoid", "relu", "leaky_relu")


@dataclass(frozen=True)
class Architecture:
    """Layer sizes 2H - encoder... - code - decoder... - 2H (paper: 40-30-25-10 | 10-20-35-40)."""

    encoder: tuple[int, ...] = (30, 25)
    code_length: int = 10
    decoder: tuple[int, ...] = (20, 35)
    activation: str = "tanh"
    inputs: int = 40

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")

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
        """The ``architecture`` section of the model card."""
        s = self.sizes
        return {
            **{k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()},
            "encoder_layers": self.encoder_layers,
            "layers": [{"in": s[l], "out": s[l + 1], "activation": a} for l, a in enumerate(self.activations())],
            "summary": "-".join(map(str, s[: self.encoder_layers + 1])) + " | "
            + "-".join(map(str, s[self.encoder_layers:])),
        }


def _act(name: str, x: torch.Tensor) -> torch.Tensor:
    if name == "tanh":
        return torch.tanh_(x)
    if name == "sigmoid":
        return torch.sigmoid_(x)
    if name == "relu":
        return torch.relu_(x)
    if name == "leaky_relu":
        return torch.nn.functional.leaky_relu_(x, 0.01)
    return x


def _act_grad(name: str, y: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """dL/d(pre-activation) from dL/dy and the activation's output y."""
    if name == "tanh":
        return torch.addcmul(d, d * y, y, value=-1.0)  # d (1 - y²) in two operations
    if name == "sigmoid":
        return d * (y * (1.0 - y))
    if name == "relu":
        return d * (y > 0)
    if name == "leaky_relu":
        return torch.where(y > 0, d, d * 0.01)
    return d


class FlatMLP:
    """All weights in one vector ``theta``; forward keeps the activations for :meth:`backward`."""

    def __init__(self, arch: Architecture, seed: int, dtype: torch.dtype = torch.float32):
        self.arch = arch
        self.acts = arch.activations()
        sizes = arch.sizes
        self.slices: list[tuple[int, int, int]] = []  # (offset, out, in)
        n = 0
        for a, b in zip(sizes[:-1], sizes[1:]):
            self.slices.append((n, b, a))
            n += a * b + b
        self.theta = torch.nn.Parameter(torch.zeros(n, dtype=dtype))
        self.theta.grad = torch.zeros(n, dtype=dtype)
        self.W = [self._view(self.theta.data, l)[0] for l in range(len(self.slices))]
        self.b = [self._view(self.theta.data, l)[1] for l in range(len(self.slices))]
        self.gW = [self._view(self.theta.grad, l)[0] for l in range(len(self.slices))]
        self.gb = [self._view(self.theta.grad, l)[1] for l in range(len(self.slices))]
        # torch's default nn.Linear initialisation (paper: "the default behavior in PyTorch")
        torch.manual_seed(seed)
        with torch.no_grad():
            for l, (_, out, inp) in enumerate(self.slices):
                lin = torch.nn.Linear(inp, out, dtype=dtype)
                self.W[l].copy_(lin.weight)
                self.b[l].copy_(lin.bias)
        self._hs: list[torch.Tensor] = []

    def _view(self, flat: torch.Tensor, l: int) -> tuple[torch.Tensor, torch.Tensor]:
        o, out, inp = self.slices[l]
        return flat[o:o + out * inp].view(out, inp), flat[o + out * inp:o + out * inp + out]

    @torch.no_grad()
    def forward(self, x: torch.Tensor, keep: bool = False) -> torch.Tensor:
        hs = [x]
        h = x
        for W, b, a in zip(self.W, self.b, self.acts):
            h = _act(a, torch.addmm(b, h, W.t()))
            hs.append(h)
        if keep:
            self._hs = hs
        return h

    @torch.no_grad()
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for W, b, a in list(zip(self.W, self.b, self.acts))[: self.arch.encoder_layers]:
            h = _act(a, torch.addmm(b, h, W.t()))
        return h

    @torch.no_grad()
    def backward(self, d_out: torch.Tensor) -> None:
        """Fill ``theta.grad`` with dL/dθ from dL/d(output) of the last :meth:`forward(keep=True)`."""
        hs, d = self._hs, d_out
        for l in range(len(self.W) - 1, -1, -1):
            d = _act_grad(self.acts[l], hs[l + 1], d)
            torch.mm(d.t(), hs[l], out=self.gW[l])
            torch.sum(d, 0, out=self.gb[l])
            if l:
                d = d @ self.W[l]

    def arrays(self) -> dict[str, np.ndarray]:
        """Weights as float64 numpy arrays W{l} (out, in), b{l} (out,) for the model file."""
        out: dict[str, np.ndarray] = {}
        for l in range(len(self.W)):
            out[f"W{l}"] = self.W[l].detach().double().numpy().copy()
            out[f"b{l}"] = self.b[l].detach().double().numpy().copy()
        return out


class ReconstructionLoss:
    """MSE of the reconstruction, optionally of the zero-exact pair D₀(E₀(x)) = AE(x) - AE(x_0).

    ``x0`` is the normalised all-zero trajectory. For the zero-exact loss the
    batch gets x_0 as an extra row; its output's gradient is minus the sum of the
    others' (d/dθ of -AE(x_0) in every residual).
    """

    def __init__(self, zero_exact: bool, x0: torch.Tensor):
        self.zero_exact = zero_exact
        self.x0 = x0.reshape(1, -1)

    def step(self, net: FlatMLP, x: torch.Tensor) -> float:
        """Loss of batch x; leaves dL/dθ in ``net.theta.grad``."""
        if self.zero_exact:
            y = net.forward(torch.cat([x, self.x0]), keep=True)
            r = y[:-1] - y[-1:] - x
        else:
            y = net.forward(x, keep=True)
            r = y - x
        flat = r.reshape(-1)
        value = float(torch.dot(flat, flat)) / flat.numel()
        d = r * (2.0 / flat.numel())
        if self.zero_exact:
            d = torch.cat([d, -d.sum(0, keepdim=True)])
        net.backward(d)
        return value

    @torch.no_grad()
    def evaluate(self, net: FlatMLP, x: torch.Tensor, chunk: int = 65536) -> float:
        """Mean squared reconstruction error over x (normalised units)."""
        off = net.forward(self.x0.clone()) if self.zero_exact else 0.0
        total = 0.0
        for a in range(0, len(x), chunk):
            xb = x[a:a + chunk]
            r = net.forward(xb) - off - xb
            total += float((r.double() ** 2).sum())
        return total / max(1, x.numel())


class TorchAutoencoder(torch.nn.Module):
    """The exported model as an ordinary torch module (physical units in and out).

    The reference the numpy codec is checked against, and the "torch module
    call" baseline of ``benchmarks/bench_codec.py``.
    """

    def __init__(self, card: dict[str, Any], arrays: dict[str, np.ndarray], horizon: int,
                 dtype: torch.dtype = torch.float64):
        super().__init__()
        specs = card["architecture"]["layers"]
        n_enc = card["architecture"]["encoder_layers"]
        mods: list[torch.nn.Module] = []
        for l, spec in enumerate(specs):
            lin = torch.nn.Linear(spec["in"], spec["out"], dtype=dtype)
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(arrays[f"W{l}"]))
                lin.bias.copy_(torch.from_numpy(arrays[f"b{l}"]))
            mods.append(lin)
            act = {"tanh": torch.nn.Tanh(), "sigmoid": torch.nn.Sigmoid(), "relu": torch.nn.ReLU(),
                   "leaky_relu": torch.nn.LeakyReLU(0.01)}.get(spec["activation"])
            if act is not None:
                mods.append(act)
        cut = sum(1 + (s["activation"] != "linear") for s in specs[:n_enc])
        self.encoder = torch.nn.Sequential(*mods[:cut])
        self.decoder = torch.nn.Sequential(*mods[cut:])
        lo = np.asarray(card["normalisation"]["lower"], float)
        hi = np.asarray(card["normalisation"]["upper"], float)
        self.register_buffer("u_mid", torch.tensor(np.tile((hi + lo) / 2, horizon), dtype=dtype))
        self.register_buffer("u_half", torch.tensor(np.tile((hi - lo) / 2, horizon), dtype=dtype))
        self.zero_exact = bool(card.get("zero_exact", False))
        with torch.no_grad():
            c0 = self.encoder((torch.zeros_like(self.u_mid) - self.u_mid) / self.u_half)
            d0 = self.u_mid + self.u_half * self.decoder(c0)
        self.register_buffer("c0", c0 if self.zero_exact else torch.zeros_like(c0))
        self.register_buffer("d0", d0 if self.zero_exact else torch.zeros_like(d0))

    def encode(self, u: torch.Tensor) -> torch.Tensor:
        return self.encoder((u - self.u_mid) / self.u_half) - self.c0

    def decode(self, c: torch.Tensor) -> torch.Tensor:
        return self.u_mid + self.u_half * self.decoder(c + self.c0) - self.d0

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(u))


def set_threads(threads: Optional[int]) -> None:
    """Intra-op threads (default 1: the project's two cores are shared)."""
    torch.set_num_threads(max(1, threads or 1))
