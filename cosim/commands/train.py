"""``dmpc train data|fit|pca|search``: the codec training pipeline (needs the ``train`` extra for fit/search)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from cosim.config import ConfigError
from cosim.outputs import check_file

DATA = Path("data") / "training" / "messages.parquet"
#: issue 5 standards, printed beside the measured figures
DATA_BAR_S = 600.0
FIT_BAR_S = 900.0


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="record training data, fit and export message codecs")
    tsub = p.add_subparsers(dest="train_command", required=True, metavar="STEP")

    d = tsub.add_parser("data", help="record every candidate of the paper's training scenarios")
    d.add_argument("--out", type=Path, default=DATA, help=f"parquet file (default {DATA})")
    d.add_argument("--scenarios", type=int, default=2000)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.add_argument("--force", action="store_true", help="overwrite an existing data file")
    d.set_defaults(func=main_data)

    f = tsub.add_parser("fit", help="train the autoencoder (torch) and export weights + model card")
    f.add_argument("--data", type=Path, default=DATA)
    f.add_argument("--out", type=Path, help="model card .json (default data/models/autoencoder_c<k>.json)")
    f.add_argument("--code-length", type=int, default=10)
    f.add_argument("--encoder", type=_ints, default=(30, 25), help="hidden sizes, e.g. 30,25")
    f.add_argument("--decoder", type=_ints, default=(20, 35), help="hidden sizes, e.g. 20,35")
    f.add_argument("--activation", default="tanh", choices=("tanh", "sigmoid", "relu", "leaky_relu"))
    f.add_argument("--epochs", type=int, default=200)
    f.add_argument("--batch", type=int, default=256)
    f.add_argument("--lr", type=float, default=0.001482)
    f.add_argument("--optimizer", default="adam", choices=("adam", "sgd"))
    f.add_argument("--schedule", default="constant", choices=("constant", "cosine"),
                   help="learning rate: constant (the paper's) or cosine decay to 0 over the epochs")
    f.add_argument("--train-fraction", type=float, default=1.0, help="share of the training scenarios to use")
    f.add_argument("--init", type=Path, help="start from this model card's weights (same architecture)")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--zero-exact", action="store_true",
                   help="train and export the zero-exact pair E(u)-E(0), D(c+E(0))-D(E(0))")
    f.add_argument("--threads", type=int, default=1, help="torch threads (default 1: shared cores)")
    f.add_argument("--quiet", action="store_true")
    f.add_argument("--force", action="store_true", help="overwrite an existing model card and weights")
    f.set_defaults(func=main_fit)

    c = tsub.add_parser("pca", help="fit the PCA baseline on the same training split")
    c.add_argument("--data", type=Path, default=DATA)
    c.add_argument("--out", type=Path, default=Path("data") / "models" / "pca.json")
    c.add_argument("--seed", type=int, default=0, help="split seed (same as fit's)")
    c.add_argument("--centred", action="store_true", help="subtract the mean (default: uncentred)")
    c.add_argument("--force", action="store_true", help="overwrite an existing model card and weights")
    c.set_defaults(func=main_pca)

    s = tsub.add_parser("search", help="Optuna search over the paper's table of hyper-parameters")
    s.add_argument("--data", type=Path, default=DATA)
    s.add_argument("--out", type=Path, default=Path("results") / "search")
    s.add_argument("--trials", type=int, default=20, help="number of trials (budget)")
    s.add_argument("--timeout", type=float, help="stop starting trials after this many seconds")
    s.add_argument("--max-epochs", type=int, help="cap on the sampled epochs (30/200/400) for a budget")
    s.add_argument("--train-fraction", type=float, default=1.0,
                   help="share of the training scenarios each trial uses (budget)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--threads", type=int, default=1)
    s.set_defaults(func=main_search)

    e = tsub.add_parser("eval", help="final cost of a model on seeded random tasks of the paper's final-cost "
                                     "experiment, beside the paper's bars")
    e.add_argument("model", type=Path, help="autoencoder model card .json")
    e.add_argument("--tasks", type=int, default=10, help="random tasks, N = 2..6 cycling (default 10)")
    e.add_argument("--dtype", default="float64", choices=("float64", "float32", "float16"))
    e.add_argument("--workers", type=int, default=2)
    e.add_argument("--out", type=Path, help="write one row per task to this CSV")
    e.set_defaults(func=main_eval)


def _bar(label: str, total: int, quiet: bool):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    if quiet:
        return None
    return Progress(TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.description}"), TimeElapsedColumn(), TimeRemainingColumn(),
                    transient=False)


def main_data(args: argparse.Namespace) -> int:
    from cosim.experiments.training_data import Recipe, generate

    if args.scenarios < 1 or args.workers < 1:
        raise ConfigError("--scenarios and --workers must be >= 1")
    check_file(args.out, args.force)
    recipe = Recipe(scenarios=args.scenarios, seed=args.seed)
    bar = _bar("scenarios", args.scenarios, args.quiet)
    if bar is None:
        ds = generate(recipe, args.out, workers=args.workers)
    else:
        with bar:
            task = bar.add_task("", total=args.scenarios)
            ds = generate(recipe, args.out, workers=args.workers,
                          progress=lambda n: bar.update(task, completed=n))
    g = ds.meta["generation"]
    ok = "PASS" if args.scenarios < 2000 or g["wall_time_s"] <= DATA_BAR_S else "FAIL"
    print(f"recorded {ds.meta['samples']} candidates of {args.scenarios} scenarios in {g['wall_time_s']:.1f} s "
          f"on {g['workers']} workers (bar for 2000 scenarios: <= {DATA_BAR_S:.0f} s: {ok})")
    print(f"median final cost {ds.meta['final_cost']['median']:.3g}, max {ds.meta['final_cost']['max']:.3g}")
    print(f"sha256 {ds.sha256}")
    print(f"data file: {args.out}")
    return 0


def _check_model_out(card: Path, force: bool) -> None:
    """A model is a card and its weights beside it: neither may overwrite a file unasked."""
    card = Path(card).with_suffix(".json")
    for path in (card, card.with_suffix(".npz")):
        check_file(path, force)


def main_fit(args: argparse.Namespace) -> int:
    from agents.codecs.autoencoder import Architecture
    from training.dataset import load
    from training.fit import FitSettings, export, fit

    out = args.out or Path("data") / "models" / f"autoencoder_c{args.code_length}.json"
    _check_model_out(out, args.force)
    ds = load(args.data)
    try:
        arch = Architecture(encoder=args.encoder, code_length=args.code_length, decoder=args.decoder,
                            activation=args.activation, inputs=ds.u.shape[1], zero_exact=args.zero_exact)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    s = FitSettings(arch=arch, epochs=args.epochs, batch=args.batch, lr=args.lr, optimizer=args.optimizer,
                    schedule=args.schedule, seed=args.seed, train_fraction=args.train_fraction,
                    threads=args.threads, init=str(args.init) if args.init else None)
    bar = _bar("epochs", args.epochs, args.quiet)
    try:
        if bar is None:
            res = fit(ds, s)
        else:
            with bar:
                task = bar.add_task("", total=args.epochs)
                res = fit(ds, s, on_epoch=lambda e, t, v: bar.update(
                    task, completed=e, description=f"train {t:.3g}  val {v:.3g}"))
    except ValueError as err:  # data and settings that cannot be fitted (e.g. too few scenarios to split)
        raise ConfigError(f"{args.data}: {err}") from None
    path = export(res, ds, out, data_path=args.data)
    train_s = sum(h["seconds"] for h in res.history)
    per200 = train_s / max(1, args.epochs) * 200
    ok = "PASS" if per200 <= FIT_BAR_S else "FAIL"
    print(f"{arch.card()['summary']} {arch.activation}{' zero-exact' if arch.zero_exact else ''}: "
          f"{args.epochs} epochs on {res.samples['train']} samples in {train_s:.1f} s "
          f"({train_s / max(1, args.epochs):.2f} s/epoch, 200 epochs: {per200:.0f} s, bar <= {FIT_BAR_S:.0f} s: {ok})")
    print(json.dumps({"best_epoch": res.best_epoch, "train_mse": res.train_mse, "validation_mse": res.val_mse,
                      "test_mse": res.test_mse, "test_mse_v": res.test_mse_physical[0],
                      "test_mse_omega": res.test_mse_physical[1], **res.diagnostics}))
    print(f"model card: {path}")
    return 0


def main_pca(args: argparse.Namespace) -> int:
    from training.dataset import load
    from training.pca import TABLE_LENGTHS, fit_and_export

    _check_model_out(args.out, args.force)
    ds = load(args.data)
    t0 = time.perf_counter()
    path, metrics = fit_and_export(ds, args.out, seed=args.seed, centred=args.centred, data_path=args.data)
    print(f"PCA fitted on {len(ds)} samples' training split in {time.perf_counter() - t0:.1f} s")
    for k in TABLE_LENGTHS:
        print(f"  k={k:2d}: validation MSE {metrics[str(k)]['validation_mse']:.4g}, "
              f"test MSE {metrics[str(k)]['test_mse']:.4g}")
    print(f"model card: {path}")
    return 0


def main_search(args: argparse.Namespace) -> int:
    from training.dataset import load
    from training.search import run_search

    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not (out / "study.db").is_file():
        raise ConfigError(f"--out {str(out)!r} is not empty and holds no study.db of an earlier search; "
                          "give a new directory (re-running into a search directory adds trials)")
    ds = load(args.data)
    summary = run_search(ds, args.out, trials=args.trials, timeout_s=args.timeout, max_epochs=args.max_epochs,
                         train_fraction=args.train_fraction, seed=args.seed, threads=args.threads)
    print(json.dumps(summary["best"], indent=None))
    print(f"{summary['trials']} trials in {summary['wall_time_s']:.0f} s; results: {args.out}")
    return 0


#: the paper's final-cost table, row RC (200 random tasks, N = 2..6): average and highest final cost
PAPER_RC_AVERAGE, PAPER_RC_HIGHEST = 6.7161e-10, 4.3815e-9
#: the paper's simulation duration by formation size (section 5.1): 200 s for N <= 4, 300 s for 5, 450 s for 6
DURATION_BY_N = {2: 200.0, 3: 200.0, 4: 200.0, 5: 300.0, 6: 450.0}


def eval_jobs(model: Path, tasks: int, dtype: str) -> list[tuple[str, dict]]:
    """Seeded random tasks of the final-cost experiment (seed s, N = 2 + s % 5), all with the model's codec."""
    from cosim.tasks import random_task

    jobs = []
    for seed in range(tasks):
        n = 2 + seed % 5
        doc = random_task(seed, n, extent=20.0, duration_s=DURATION_BY_N[n])
        doc.update(engine="inproc", plant={"model": "exact_unicycle"},
                   codec={"name": "autoencoder", "model": str(model), "dtype": dtype})
        jobs.append((doc["name"], doc))
    return jobs


def main_eval(args: argparse.Namespace) -> int:
    import csv
    import multiprocessing as mp

    import numpy as np

    from cosim.experiments.batch import run_one

    if args.tasks < 1 or args.workers < 1:
        raise ConfigError("--tasks and --workers must be >= 1")
    if not Path(args.model).is_file():
        raise ConfigError(f"model card {str(args.model)!r} does not exist")
    t0 = time.perf_counter()
    rows = []
    with mp.get_context("spawn").Pool(min(args.workers, args.tasks)) as pool:  # each task printed when done
        for o in pool.imap_unordered(run_one, eval_jobs(args.model, args.tasks, args.dtype)):
            rows.append({"task": o.label, "n": len(o.summary["agents"]), "complete": o.summary["complete"],
                         "final_cost": o.summary["final_cost"]})
            print(f"  {o.label:<16} N={rows[-1]['n']}  final cost {rows[-1]['final_cost']:.3e}  "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    costs = np.array([r["final_cost"] for r in rows], dtype=float)
    avg, hi = float(np.mean(costs)), float(np.max(costs))
    print(f"{args.model} ({args.dtype}) on {len(rows)} tasks in {time.perf_counter() - t0:.0f} s: average "
          f"{avg:.3e} (paper {PAPER_RC_AVERAGE:.3e}: {'PASS' if avg <= PAPER_RC_AVERAGE else 'FAIL'}), lowest "
          f"{costs.min():.3e}, highest {hi:.3e} (paper {PAPER_RC_HIGHEST:.3e}: "
          f"{'PASS' if hi <= PAPER_RC_HIGHEST else 'FAIL'})")
    if args.out:
        with Path(args.out).open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(sorted(rows, key=lambda r: r["task"]))
    return 0 if avg <= PAPER_RC_AVERAGE and hi <= PAPER_RC_HIGHEST else 1
