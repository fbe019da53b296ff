"""Fitting the autoencoder (paper section 4) and exporting it as weights + model card.

Defaults are the paper's best setting (Table "Hyperparameter setting with lowest
mean validation loss"): 40-30-25-10 | 10-20-35-40, tanh, linear last layer,
Adam, lr 0.001482, batch 256, MSE, 200 epochs. The split is 70/10/20 by
*scenario* (all messages of one scenario land in one set: consecutive messages
are nearly equal, a per-sample split would leak). Inputs are normalised by the
input bounds, x = (u - mid)/half ∈ [-1, 1]; losses are MSE in those units. The
weights of the epoch with the lowest validation loss are kept.
"""

from __future__ import annotations

import copy
import csv
import math
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
import torch

from agents.codecs.autoencoder import Architecture
from agents.codecs.modelfile import bounds_scaling, read_model, write_model
from agents.settings import Bounds
from training.dataset import Dataset
from training.mlp import TorchAutoencoder, set_threads

#: the input bounds the recipe's controller uses (normalisation of the data)
BOUNDS = Bounds()
LOWER = np.array([BOUNDS.v[0], BOUNDS.omega[0]])
UPPER = np.array([BOUNDS.v[1], BOUNDS.omega[1]])


@dataclass(frozen=True)
class FitSettings:
    """Hyper-parameters of one training run (defaults: the paper's best setting, constant learning rate)."""

    arch: Architecture = Architecture()
    epochs: int = 200
    batch: int = 256
    lr: float = 0.001482
    optimizer: str = "adam"  # "adam" or "sgd"
    #: "constant" (the paper's) or "cosine": lr decays as lr·(1 + cos(π e/E))/2 over the E epochs
    schedule: str = "constant"
    seed: int = 0
    split: tuple[float, float, float] = (0.7, 0.1, 0.2)
    train_fraction: float = 1.0  # use only this share of the training scenarios (search budget)
    threads: int = 1
    #: start from this model file's weights (same architecture) instead of torch's initialisation
    init: Optional[str] = None

    def card(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("arch")
        return {**d, "zero_exact": self.arch.zero_exact}


@dataclass
class FitResult:
    net: TorchAutoencoder
    settings: FitSettings
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    train_mse: float = math.nan
    val_mse: float = math.nan
    test_mse: float = math.nan
    test_mse_physical: tuple[float, float] = (math.nan, math.nan)  # (v in (m/s)², ω in (rad/s)²)
    diagnostics: dict[str, float] = field(default_factory=dict)
    wall_time_s: float = 0.0
    samples: dict[str, int] = field(default_factory=dict)
    scenarios: dict[str, int] = field(default_factory=dict)


def split_by_scenario(scenario: np.ndarray, fractions: tuple[float, float, float],
                      seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample indices of train/validation/test, drawn by scenario (seeded)."""
    ids = np.unique(scenario)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(ids)
    n_tr = int(round(fractions[0] * len(ids)))
    n_va = int(round(fractions[1] * len(ids)))
    parts = (perm[:n_tr], perm[n_tr:n_tr + n_va], perm[n_tr + n_va:])
    return tuple(np.flatnonzero(np.isin(scenario, np.sort(p))) for p in parts)  # type: ignore[return-value]


def normalise(u: np.ndarray, horizon: int) -> np.ndarray:
    mid, half = bounds_scaling(LOWER, UPPER, horizon)
    return (u - mid) / half


def make_optimizer(s: FitSettings, params) -> torch.optim.Optimizer:
    params = list(params)
    if s.optimizer == "adam":  # fused: one kernel for all 12 tensors, ~1.5x faster epochs here (bench_training)
        return torch.optim.Adam(params, lr=s.lr, fused=True)
    if s.optimizer == "sgd":
        return torch.optim.SGD(params, lr=s.lr)
    raise ValueError(f"optimizer must be 'adam' or 'sgd', got {s.optimizer!r}")


def _schedule(s: FitSettings, opt: torch.optim.Optimizer) -> Optional[torch.optim.lr_scheduler.LRScheduler]:
    if s.schedule == "constant":
        return None
    if s.schedule == "cosine":
        return torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=s.epochs)
    raise ValueError(f"schedule must be 'constant' or 'cosine', got {s.schedule!r}")


def train_epoch(net: TorchAutoencoder, opt: torch.optim.Optimizer, x: torch.Tensor, batch: int,
                gen: torch.Generator) -> float:
    """One pass over x in shuffled mini-batches (MSE, autograd); the running mean training loss."""
    xe = torch.index_select(x, 0, torch.randperm(len(x), generator=gen))
    total = 0.0
    for a in range(0, len(x), batch):
        xb = xe[a:a + batch]
        loss = torch.nn.functional.mse_loss(net(xb), xb)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total += float(loss.detach()) * len(xb)
    return total / len(x)


@torch.no_grad()
def evaluate(net: TorchAutoencoder, x: torch.Tensor, chunk: int = 65536) -> float:
    """Mean squared reconstruction error over x (normalised units)."""
    total = 0.0
    for a in range(0, len(x), chunk):
        xb = x[a:a + chunk]
        total += float(((net(xb) - xb).double() ** 2).sum())
    return total / max(1, x.numel())


EpochCallback = Callable[[int, float, float], None]


def fit(ds: Dataset, s: FitSettings, on_epoch: Optional[EpochCallback] = None) -> FitResult:
    """Train on ``ds``; ``on_epoch(epoch, train_mse, val_mse)`` after every epoch (may raise to stop)."""
    set_threads(s.threads)
    t0 = time.perf_counter()
    horizon = ds.u.shape[1] // 2
    if s.arch.inputs != ds.u.shape[1]:
        raise ValueError(f"architecture takes {s.arch.inputs} inputs, the data has {ds.u.shape[1]}")
    tr, va, te = split_by_scenario(ds.scenario, s.split, s.seed)
    if s.train_fraction < 1.0:
        keep = np.unique(ds.scenario[tr])
        keep = np.random.default_rng(s.seed + 1).permutation(keep)[: max(1, int(s.train_fraction * len(keep)))]
        tr = tr[np.isin(ds.scenario[tr], keep)]
    if min(len(tr), len(va), len(te)) == 0:
        raise ValueError(f"split {s.split} of {len(np.unique(ds.scenario))} scenarios leaves a set empty")
    x = torch.from_numpy(normalise(ds.u, horizon).astype(np.float32))
    xtr, xva, xte = x[torch.from_numpy(tr)], x[torch.from_numpy(va)], x[torch.from_numpy(te)]
    net = _initial_network(s)
    opt = make_optimizer(s, net.parameters())
    sched = _schedule(s, opt)
    gen = torch.Generator().manual_seed(s.seed)
    res = FitResult(net, s, samples={"train": len(tr), "validation": len(va), "test": len(te)},
                    scenarios={k: int(len(np.unique(ds.scenario[i]))) for k, i in
                               (("train", tr), ("validation", va), ("test", te))})
    best_val, best_state = math.inf, copy.deepcopy(net.state_dict())
    for epoch in range(1, s.epochs + 1):
        te0 = time.perf_counter()
        train = train_epoch(net, opt, xtr, s.batch, gen)
        if sched is not None:
            sched.step()
        val = evaluate(net, xva)
        if not math.isfinite(val):
            raise FloatingPointError(f"validation loss is {val} at epoch {epoch} (lr {s.lr} too large?)")
        if val < best_val:
            best_val, best_state, res.best_epoch = val, copy.deepcopy(net.state_dict()), epoch
        res.history.append({"epoch": epoch, "train_mse": train, "val_mse": val,
                            "seconds": time.perf_counter() - te0})
        if on_epoch:
            on_epoch(epoch, train, val)
    net.load_state_dict(best_state)
    res.train_mse = evaluate(net, xtr)
    res.val_mse = best_val
    res.test_mse = evaluate(net, xte)
    res.test_mse_physical = _physical_mse(net, xte, horizon)
    res.diagnostics = _diagnostics(net, ds.u[te], horizon)
    res.wall_time_s = time.perf_counter() - t0
    return res


def _initial_network(s: FitSettings) -> TorchAutoencoder:
    net = TorchAutoencoder(s.arch, LOWER, UPPER, seed=s.seed)
    if s.init is None:
        return net
    card, arrays = read_model(Path(s.init), "autoencoder")
    start = TorchAutoencoder.from_model(card, arrays, dtype=torch.float32)
    if start.arch != s.arch or not torch.equal(start.u_half, net.u_half):
        raise ValueError(f"--init {s.init}: its architecture {start.arch} or input bounds are not the ones to "
                         f"train, {s.arch}")
    net.load_state_dict(start.state_dict())
    return net


def _physical_mse(net: TorchAutoencoder, x: torch.Tensor, horizon: int) -> tuple[float, float]:
    _, half = bounds_scaling(LOWER, UPPER, horizon)
    with torch.no_grad():
        r = (net(x) - x).double().numpy() * half
    return float(np.mean(r[:, 0::2] ** 2)), float(np.mean(r[:, 1::2] ** 2))


@torch.no_grad()
def _diagnostics(net: TorchAutoencoder, u_test: np.ndarray, horizon: int) -> dict[str, float]:
    """What sets the closed-loop floor: the error at u = 0 and on near-converged candidates."""
    _, half = bounds_scaling(LOWER, UPPER, horizon)
    x0 = net.x0.reshape(1, -1)
    zero = (net(x0) - x0).double().numpy() * half
    out = {"zero_reconstruction_max_abs": float(np.max(np.abs(zero)))}
    size = np.max(np.abs(u_test) / np.tile(UPPER, horizon), axis=1)  # ‖x‖∞ in normalised units
    for th in (1e-2, 1e-4):
        sel = size < th
        out[f"test_samples_below_{th:g}"] = int(sel.sum())
        if sel.any():
            x = torch.from_numpy(normalise(u_test[sel], horizon).astype(np.float32))
            r = (net(x) - x).double().numpy()
            out[f"rmse_below_{th:g}"] = float(np.sqrt(np.mean(r ** 2)))
    return out


# -- export ---------------------------------------------------------------------------------
METRICS_NOTES = {
    "*_mse": "mean squared reconstruction error over the set, normalised units (inputs scaled to [-1, 1])",
    "test_mse_physical": "the same in physical units, per channel",
    "zero_reconstruction_max_abs": "max |decode(encode(0))| in physical units (m/s, rad/s): the offset a converged "
                                   "agent's peers see instead of its zero trajectory",
    "test_samples_below_<t>, rmse_below_<t>": "test samples with max|x| < t (near-converged candidates) and "
                                              "their RMS reconstruction error (normalised units)",
}


def model_card(res: FitResult, ds: Dataset, data_path: Optional[Path], name: str) -> dict[str, Any]:
    from importlib.metadata import version

    s = res.settings
    return {
        "kind": "autoencoder",
        "name": name,
        "description": "Learned 2H -> code -> 2H autoencoder of candidate input trajectories (paper section 4)"
        + ("; zero-exact: E0(u)=E(u)-E(0), D0(c)=D(c+E(0))-D(E(0)), trained with that correction"
           if s.arch.zero_exact else ""),
        "horizon": ds.u.shape[1] // 2,
        "input_layout": "u (H, 2) flattened row-major: v_0, omega_0, v_1, omega_1, ...",
        "architecture": s.arch.card(),
        "zero_exact": s.arch.zero_exact,
        "normalisation": {"type": "bounds", "lower": LOWER.tolist(), "upper": UPPER.tolist(),
                          "formula": "x = (u - (upper+lower)/2) / ((upper-lower)/2), per channel"},
        "training": {
            **s.card(),
            "loss": "MSE in normalised units",
            "best_epoch": res.best_epoch,
            "wall_time_s": round(res.wall_time_s, 1),
            "samples": res.samples,
            "scenarios": res.scenarios,
        },
        "metrics": {
            "train_mse": res.train_mse,
            "validation_mse": res.val_mse,
            "test_mse": res.test_mse,
            "test_mse_physical": {"v_m2_s2": res.test_mse_physical[0], "omega_rad2_s2": res.test_mse_physical[1]},
            **res.diagnostics,
        },
        "metrics_notes": METRICS_NOTES,
        "dataset": {"path": str(data_path) if data_path else None, "sha256": ds.sha256,
                    "samples": len(ds), "scenarios": int(ds.meta.get("scenarios", 0)),
                    "recipe": ds.meta.get("recipe")},
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
                     "dmpc-cosim": version("dmpc-cosim")},
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def export(res: FitResult, ds: Dataset, out: Path, data_path: Optional[Path] = None,
           name: Optional[str] = None) -> Path:
    """Weights + card at ``out`` (.json/.npz), loss history (.csv) and curves (.png) beside them."""
    out = Path(out).with_suffix(".json")
    card = model_card(res, ds, data_path, name or out.stem)
    path = write_model(out, card, res.net.arrays())
    hist = out.with_name(out.stem + "_history.csv")
    with hist.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(res.history[0]))
        w.writeheader()
        w.writerows(res.history)
    plot_losses(res, out.with_name(out.stem + "_loss.png"))
    return path


def plot_losses(res: FitResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in res.history]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.semilogy(ep, [h["train_mse"] for h in res.history], label="training (running mean over the epoch)")
    ax.semilogy(ep, [h["val_mse"] for h in res.history], label="validation")
    ax.axvline(res.best_epoch, color="grey", ls=":", label=f"best validation, epoch {res.best_epoch}")
    ax.axhline(res.test_mse, color="k", lw=0.8, ls="--", label=f"test MSE {res.test_mse:.3g}")
    a = res.settings.arch
    ax.set(xlabel="epoch", ylabel="MSE (normalised inputs)",
           title=f"autoencoder {a.card()['summary']}, {a.activation}" + (", zero-exact" if a.zero_exact else ""))
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def with_arch(s: FitSettings, **arch: Any) -> FitSettings:
    return replace(s, arch=replace(s.arch, **arch))
