"""Fitting the PCA baseline on the autoencoder's training split (numpy only).

Principal directions of the normalised candidates x = (u - mid)/half from the
eigen-decomposition of the 2H × 2H second-moment matrix (uncentred, the default:
then u = 0 has code 0 and decodes to exactly 0) or covariance (``centred``).
The same scenario split as :mod:`training.fit`, so test MSEs compare.
"""

from __future__ import annotations

import platform
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Optional

import numpy as np

from agents.codecs.modelfile import write_model
from training.dataset import Dataset
from training.fit import LOWER, UPPER, normalise, split_by_scenario

TABLE_LENGTHS = (3, 5, 8, 10, 15)


def fit_pca(x: np.ndarray, centred: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(components (2H, 2H) as rows by decreasing variance, singular values σ, mean) of x (M, 2H)."""
    mean = x.mean(axis=0) if centred else np.zeros(x.shape[1])
    xc = x - mean
    moment = xc.T @ xc / len(xc)
    ev, vec = np.linalg.eigh(moment)
    order = np.argsort(ev)[::-1]
    comps = vec[:, order].T
    # a fixed sign per direction (largest entry positive) so refits give the same file
    comps *= np.sign(comps[np.arange(len(comps)), np.argmax(np.abs(comps), axis=1)])[:, None]
    return comps, np.sqrt(np.maximum(ev[order], 0.0) * len(xc)), mean


def reconstruction_mse(x: np.ndarray, comps: np.ndarray, mean: np.ndarray, k: int) -> float:
    v = comps[:k]
    r = mean + (x - mean) @ v.T @ v - x
    return float(np.mean(r ** 2))


def fit_and_export(ds: Dataset, out: Path, seed: int = 0, split=(0.7, 0.1, 0.2), centred: bool = False,
                   data_path: Optional[Path] = None) -> tuple[Path, dict[str, Any]]:
    """Fit on the training split, write weights + card; returns the card path and MSEs per length."""
    from importlib.metadata import version

    horizon = ds.u.shape[1] // 2
    tr, va, te = split_by_scenario(ds.scenario, split, seed)
    x = normalise(ds.u, horizon)
    comps, sv, mean = fit_pca(x[tr], centred)
    lengths = sorted(set(TABLE_LENGTHS) | {1, 2, 4, 20, 2 * horizon})
    metrics = {str(k): {"validation_mse": reconstruction_mse(x[va], comps, mean, k),
                        "test_mse": reconstruction_mse(x[te], comps, mean, k)} for k in lengths}
    card = {
        "kind": "pca",
        "name": Path(out).stem,
        "description": "PCA of normalised candidate input trajectories; codec.code_length picks the first k "
                       "components" + (" (centred)" if centred else " (uncentred: u = 0 decodes to exactly 0)"),
        "horizon": horizon,
        "input_layout": "u (H, 2) flattened row-major: v_0, omega_0, v_1, omega_1, ...",
        "centred": centred,
        "normalisation": {"type": "bounds", "lower": LOWER.tolist(), "upper": UPPER.tolist(),
                          "formula": "x = (u - (upper+lower)/2) / ((upper-lower)/2), per channel"},
        "training": {"seed": seed, "split": list(split), "samples": int(len(tr))},
        "metrics": {"by_code_length": metrics,
                    "explained_fraction": (np.cumsum(sv ** 2) / np.sum(sv ** 2))[: 2 * horizon].tolist()},
        "dataset": {"path": str(data_path) if data_path else None, "sha256": ds.sha256, "samples": len(ds)},
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "dmpc-cosim": version("dmpc-cosim")},
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    path = write_model(out, card, {"components": comps, "singular_values": sv, "mean": mean})
    return path, metrics
