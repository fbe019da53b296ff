"""Hyper-parameter search with Optuna over the paper's table of considered settings.

Table "Summary of considered hyperparameters": outer/inner encoder sizes
{26, 30, 35}/{15, 20, 25}, code length {3, 5, 8, 10}, inner/outer decoder sizes
{15, 20, 25}/{25, 30, 35}, epochs {30, 200, 400}, activation {sigmoid, ReLU,
leaky ReLU, tanh}, batch {256, 512}, learning rate round(X/q)q with q = 1e-6,
X ~ U(0, 0.01], optimizer {Adam, SGD}. The objective is the lowest
validation loss over the epochs (as in the paper). TPE sampling, median
pruning on the per-epoch validation loss; the study lives in an SQLite file in
the output directory, so re-running adds trials. A CPU budget is set by
``trials``, ``timeout_s``, ``max_epochs`` (caps the sampled epochs) and
``train_fraction`` (share of training scenarios per trial); the summary records them.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

from agents.codecs.autoencoder import Architecture
from training.dataset import Dataset
from training.fit import FitSettings, fit

SPACE: dict[str, list[Any]] = {
    "enc_outer": [26, 30, 35],
    "enc_inner": [15, 20, 25],
    "code_length": [3, 5, 8, 10],
    "dec_inner": [15, 20, 25],
    "dec_outer": [25, 30, 35],
    "epochs": [30, 200, 400],
    "activation": ["sigmoid", "relu", "leaky_relu", "tanh"],
    "batch": [256, 512],
    "optimizer": ["adam", "sgd"],
}


def settings_of(params: dict[str, Any], seed: int, max_epochs: Optional[int], train_fraction: float,
                threads: int) -> FitSettings:
    arch = Architecture(encoder=(params["enc_outer"], params["enc_inner"]), code_length=params["code_length"],
                        decoder=(params["dec_inner"], params["dec_outer"]), activation=params["activation"])
    epochs = params["epochs"] if max_epochs is None else min(params["epochs"], max_epochs)
    lr = round(params["lr"], 6)  # the table's grid q = 1e-6, without float residue
    return FitSettings(arch=arch, epochs=epochs, batch=params["batch"], lr=lr,
                       optimizer=params["optimizer"], seed=seed, train_fraction=train_fraction, threads=threads)


def run_search(ds: Dataset, out: Path, trials: int, timeout_s: Optional[float] = None,
               max_epochs: Optional[int] = None, train_fraction: float = 1.0, seed: int = 0,
               threads: int = 1) -> dict[str, Any]:
    import optuna

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name="autoencoder", direction="minimize", storage=f"sqlite:///{out / 'study.db'}",
        load_if_exists=True, sampler=optuna.samplers.TPESampler(seed=seed),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=5))

    def objective(trial: "optuna.Trial") -> float:
        params = {k: trial.suggest_categorical(k, v) for k, v in SPACE.items()}
        params["lr"] = trial.suggest_float("lr", 1e-6, 0.01, step=1e-6)
        s = settings_of(params, seed, max_epochs, train_fraction, threads)
        trial.set_user_attr("epochs_run", s.epochs)

        def on_epoch(epoch: int, train: float, val: float) -> None:
            trial.report(val, epoch)
            if trial.should_prune():
                raise optuna.TrialPruned()

        try:
            res = fit(ds, s, on_epoch=on_epoch)
        except FloatingPointError:
            return math.inf  # diverged (e.g. a large SGD learning rate): the worst value, not a crash
        trial.set_user_attr("test_mse", res.test_mse)
        trial.set_user_attr("seconds", res.wall_time_s)
        return res.val_mse

    t0 = time.perf_counter()
    from rich.progress import Progress

    with Progress(transient=False) as bar:
        task = bar.add_task("trials", total=trials)
        study.optimize(objective, n_trials=trials, timeout=timeout_s,
                       callbacks=[lambda st, tr: bar.advance(task)], catch=())
    wall = time.perf_counter() - t0
    df = study.trials_dataframe()
    df.to_csv(out / "trials.csv", index=False)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and math.isfinite(t.value)]
    summary = {
        "trials": len(study.trials),
        "completed": len(done),
        "pruned": sum(t.state == optuna.trial.TrialState.PRUNED for t in study.trials),
        "wall_time_s": wall,
        "budget": {"trials": trials, "timeout_s": timeout_s, "max_epochs": max_epochs,
                   "train_fraction": train_fraction},
        "dataset_sha256": ds.sha256,
        "space": {**SPACE, "lr": "round(X/1e-6)*1e-6, X ~ U(0, 0.01]"},
        "best": _entry(min(done, key=lambda t: t.value)) if done else None,
        "best_by_code_length": _best_by_length(done),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_search(study, out / "search.png")
    return summary


def _entry(t) -> dict[str, Any]:
    """A trial's value and settings as run (lr on its 1e-6 grid, epochs after the budget cap)."""
    return {"trial": t.number, "validation_mse": t.value, **t.params, "lr": round(t.params["lr"], 6),
            "epochs_run": t.user_attrs.get("epochs_run"), "test_mse": t.user_attrs.get("test_mse")}


def _best_by_length(done: list) -> dict[str, Any]:
    best: dict[str, Any] = {}
    for t in done:
        k = str(t.params["code_length"])
        if k not in best or t.value < best[k]["validation_mse"]:
            best[k] = _entry(t)
    return dict(sorted(best.items(), key=lambda kv: int(kv[0])))


def plot_search(study, path: Path) -> None:
    """Like the paper's figure: lowest validation loss per setting, by code length, and sorted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna

    rows = []
    for t in study.trials:
        if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None and math.isfinite(t.value):
            rows.append((t.params["code_length"], t.value, False))
        elif t.state == optuna.trial.TrialState.PRUNED and t.intermediate_values:
            rows.append((t.params["code_length"], min(t.intermediate_values.values()), True))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    lengths = SPACE["code_length"]
    colours = dict(zip(lengths, plt.cm.viridis(np.linspace(0, 0.9, len(lengths)))))
    rng = np.random.default_rng(0)
    for k in lengths:
        vals = [(v, p) for c, v, p in rows if c == k]
        if not vals:
            continue
        x = lengths.index(k) + rng.uniform(-0.15, 0.15, len(vals))
        a1.scatter(x, [v for v, _ in vals], s=18, color=colours[k],
                   facecolors=["none" if p else colours[k] for _, p in vals])
    a1.set_xticks(range(len(lengths)), [str(k) for k in lengths])
    a1.set(xlabel="code length", ylabel="lowest validation MSE", yscale="log",
           title="by code length (hollow: pruned, best so far)")
    done = sorted((v, c) for c, v, p in rows if not p and c != 3)
    a2.scatter(range(len(done)), [v for v, _ in done], s=14, c=[colours[c] for _, c in done])
    a2.set(xlabel="setting (sorted)", ylabel="lowest validation MSE", yscale="log",
           title="completed settings, code length 3 excluded")
    for ax in (a1, a2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
