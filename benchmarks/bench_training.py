"""Epoch time of autoencoder training: plain torch autograd (today) beside the former hand-written backward pass.

Both paths train the paper's network (40-30-25-10 | 10-20-35-40, tanh, Adam,
batch 256, MSE) on the same samples, one thread, in the same run, alternating
so load on the shared cores hits both alike; best of ``--repeats`` epochs each.
The hand-written path (``FlatMLP`` + ``ReconstructionLoss``: one flat parameter
vector, backward written out by hand) is loaded from the commit that still had
it (``--baseline``), so the comparison needs no copy of it in the tree.
docs/training.md records the figures and the decision.

    python benchmarks/bench_training.py [--data data/training/messages.parquet] [--samples 65536]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
#: the last commit with the hand-written backward pass in training/mlp.py
BASELINE = "b9a3feb"
#: the paper's training set: 70 % of 2000 scenarios x 960 candidates (training split of `dmpc train data`)
PAPER_SAMPLES = 1_344_000


def load_baseline(rev: str):
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:training/mlp.py"], check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "mlp_handwritten.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("mlp_handwritten", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def samples(data: Path | None, n: int) -> torch.Tensor:
    if data is not None:
        from training.dataset import load
        from training.fit import normalise

        u = load(data, verify=False).u[:n]
        return torch.from_numpy(normalise(u, u.shape[1] // 2).astype(np.float32))
    return torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (n, 40)).astype(np.float32))


def handwritten_epoch(old, x: torch.Tensor, batch: int):
    net = old.FlatMLP(old.Architecture(), seed=0)
    loss = old.ReconstructionLoss(False, torch.zeros(1, 40))
    opt = torch.optim.Adam([net.theta], lr=0.001482)

    def epoch(gen: torch.Generator) -> float:
        xe = torch.index_select(x, 0, torch.randperm(len(x), generator=gen))
        total = 0.0
        for a in range(0, len(x), batch):
            xb = xe[a:a + batch]
            total += loss.step(net, xb) * len(xb)
            opt.step()
        return total / len(x)

    return epoch


def autograd_epoch(x: torch.Tensor, batch: int):
    from training.fit import LOWER, UPPER, FitSettings, make_optimizer, train_epoch
    from training.mlp import TorchAutoencoder

    s = FitSettings()
    net = TorchAutoencoder(s.arch, LOWER, UPPER, seed=0)
    opt = make_optimizer(s, net.parameters())
    return lambda gen: train_epoch(net, opt, x, batch, gen)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="a `dmpc train data` file (default: uniform random samples)")
    ap.add_argument("--samples", type=int, default=65536)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE, help="commit holding the hand-written path")
    args = ap.parse_args()
    torch.set_num_threads(1)
    x = samples(args.data, args.samples)
    paths = {"hand-written backward (former)": handwritten_epoch(load_baseline(args.baseline), x, args.batch),
             "torch autograd (today)": autograd_epoch(x, args.batch)}
    best = {k: float("inf") for k in paths}
    loss = {}
    gen = {k: torch.Generator().manual_seed(0) for k in paths}
    for _ in range(args.repeats):
        for name, epoch in paths.items():
            t0 = time.perf_counter()
            loss[name] = epoch(gen[name])
            best[name] = min(best[name], time.perf_counter() - t0)
    steps = -(-len(x) // args.batch)
    print(f"{len(x)} samples, batch {args.batch}, {steps} steps per epoch, 1 thread, best of {args.repeats} epochs, "
          f"torch {torch.__version__}")
    for name, t in best.items():
        paper = t / len(x) * PAPER_SAMPLES * 200
        print(f"  {name:<32} {t:7.3f} s/epoch  {t / steps * 1e6:7.0f} us/step  "
              f"paper's 200 epochs x {PAPER_SAMPLES} samples: {paper / 60:5.1f} min  (last epoch loss {loss[name]:.3g})")
    a, h = best["torch autograd (today)"], best["hand-written backward (former)"]
    print(f"autograd / hand-written epoch time: {a / h:.2f}")


if __name__ == "__main__":
    main()
