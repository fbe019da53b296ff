"""``dmpc sweep plot``: a metric of a sweep against one grid key (lines) or two (heatmaps), docs/sweeps.md.

The metric is averaged over the runs of each cell (seeds; ``success`` becomes the
fraction of runs that succeeded); rows with an error count as failures for
``success`` and are left out of other metrics. Every other axis of the sweep
makes one line (1-D) or one panel (2-D). A metric that is positive and spans
more than two decades (final costs) is drawn on a log scale.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import yaml  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402

from dmpc.errors import InputFileError, InvalidInput  # noqa: E402


def read_sweep(directory: Path) -> tuple[pd.DataFrame, list[str]]:
    """A sweep directory's table and its axes (from ``spec.yaml``)."""
    directory = Path(directory)
    try:
        table = pd.read_parquet(directory / "table.parquet")
        axes = list(yaml.safe_load((directory / "spec.yaml").read_text())["grid"])
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as err:
        raise InputFileError(f"sweep directory {str(directory)!r}: no readable table.parquet and spec.yaml "
                             f"({type(err).__name__}: {err})") from None
    return table, axes


def cell_means(table: pd.DataFrame, keys: list[str], metric: str) -> pd.Series:
    """The metric averaged over the runs of each combination of ``keys``."""
    if metric not in table:
        numeric = [c for c in table.columns if pd.api.types.is_numeric_dtype(table[c])]
        raise InvalidInput(f"--metric {metric!r}: not a column of the table (e.g. {', '.join(numeric[:12])})")
    values = pd.to_numeric(table[metric].astype(float) if table[metric].dtype == bool else table[metric],
                           errors="coerce")
    if metric == "success":
        values = values.fillna(0.0)
    return values.groupby([table[k] for k in keys], sort=False, dropna=False).mean()


def _norm(values: np.ndarray):
    finite = values[np.isfinite(values)]
    if len(finite) and finite.min() > 0 and finite.max() / finite.min() > 100:
        return LogNorm(finite.min(), finite.max())
    return Normalize(*(finite.min(), finite.max()) if len(finite) else (0, 1))


def _groups(table: pd.DataFrame, others: list[str]) -> list[tuple]:
    return list(itertools.product(*[list(dict.fromkeys(table[k])) for k in others])) if others else [()]


def _label(others: list[str], combo: tuple) -> str:
    return ", ".join(f"{k}={v}" for k, v in zip(others, combo)) or "all runs"


def plot_lines(table: pd.DataFrame, axes: list[str], x: str, metric: str, path: Path) -> None:
    others = [a for a in axes if a != x]
    means = cell_means(table, others + [x], metric)
    xs = list(dict.fromkeys(table[x]))
    numeric = all(isinstance(v, (int, float, np.number)) for v in xs)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, combo in enumerate(_groups(table, others)):
        ys = [means.get(combo + (v,), np.nan) for v in xs]
        ax.plot(xs if numeric else range(len(xs)), ys, marker="osd^v<>"[i % 7], label=_label(others, combo))
    finite = np.array([v for v in means.to_numpy(float) if np.isfinite(v)])
    if isinstance(_norm(finite), LogNorm):
        ax.set_yscale("log")
    if not numeric:
        ax.set_xticks(range(len(xs)), [str(v) for v in xs])
    ax.set_xlabel(x)
    ax.set_ylabel(metric + (" (fraction of runs)" if metric == "success" else ""))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_heatmaps(table: pd.DataFrame, axes: list[str], x: str, y: str, metric: str, path: Path) -> None:
    others = [a for a in axes if a not in (x, y)]
    means = cell_means(table, others + [y, x], metric)
    xs, ys = list(dict.fromkeys(table[x])), list(dict.fromkeys(table[y]))
    combos = _groups(table, others)
    ncols = len(set(table[others[-1]])) if others else 1
    nrows = math.ceil(len(combos) / ncols)
    norm = _norm(means.to_numpy(float))
    fig, grid = plt.subplots(nrows, ncols, figsize=(3.6 * ncols + 1.2, 3.2 * nrows + 0.3), squeeze=False,
                             layout="constrained")
    for ax, combo in zip(grid.flat, combos):
        cells = np.array([[means.get(combo + (vy, vx), np.nan) for vx in xs] for vy in ys], dtype=float)
        image = ax.imshow(cells, origin="lower", aspect="auto", cmap="viridis", norm=norm)
        for (r, c), v in np.ndenumerate(cells):
            if np.isfinite(v):
                ax.text(c, r, f"{v:.2g}", ha="center", va="center", fontsize=6, color="w")
        ax.set_xticks(range(len(xs)), [str(v) for v in xs], fontsize=7)
        ax.set_yticks(range(len(ys)), [str(v) for v in ys], fontsize=7)
        ax.set_title(_label(others, combo), fontsize=8)
        ax.set_xlabel(x, fontsize=7)
        ax.set_ylabel(y, fontsize=7)
    for ax in list(grid.flat)[len(combos):]:
        ax.set_axis_off()
    fig.colorbar(image, ax=grid, label=metric + (" (fraction of runs)" if metric == "success" else ""))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_sweep(directory: Path, x: str, y: Optional[str], metric: str, png: Optional[Path] = None) -> Path:
    """Draw ``metric`` of the sweep in ``directory`` against ``x`` (and ``y``); returns the figure's path."""
    from cosim.outputs import MANIFEST, check_file, mark_directory

    table, axes = read_sweep(directory)
    for flag, key in (("--x", x), ("--y", y)):
        if key is not None and key not in axes:
            raise InvalidInput(f"{flag} {key!r}: not an axis of this sweep (axes: {', '.join(axes)})")
    if y == x:
        raise InvalidInput(f"--y {y!r}: the same key as --x")
    default = Path(directory) / f"{metric}_by_{x}{'_' + y if y else ''}.png".replace("/", "_")
    path = check_file(png or default, force=png is None)
    if y is None:
        plot_lines(table, axes, x, metric, path)
    else:
        plot_heatmaps(table, axes, x, y, metric, path)
    if png is None and (Path(directory) / MANIFEST).is_file():
        mark_directory(Path(directory))
    return path
