"""``dmpc experiment codec-table``: closed-loop accuracy of every codec and code length.

One command, from the training data to the table: it trains autoencoders per
code length (3, 5, 8, 10, 15), each as the paper's plain network and as the
zero-exact variant (:mod:`agents.codecs.autoencoder`), with fewer epochs than the
shipped models (default 30, the smallest setting of the paper's search table),
fits PCA on the same training split, then runs every codec on the paper example and on ten seeded random tasks
(N = 2..4 cycling, centre start and goal uniform in [-20, 20)² × [-π, π), offsets on
a 1 m circle, T = 200 s, exact unicycle plant; :func:`cosim.tasks.random_task`),
with the code sent as float64 and as float16. Rows also cover full communication
(identity float64/float16), the shipped autoencoders (200 epochs) and uniform
quantisation. Written to ``OUT``: ``table.md``, ``table.csv`` (one row per codec),
``runs.csv`` (one row per run), ``codec_table.png``, ``meta.json``, ``models/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from cosim.config import ConfigError
from cosim.executor import run_tasks
from cosim.outputs import mark_directory

LENGTHS = (3, 5, 8, 10, 15)
TASK_SEEDS = tuple(range(10))


@dataclass(frozen=True)
class CodecRow:
    """One codec configuration of the table."""

    label: str
    family: str  # identity, autoencoder, autoencoder (shipped), pca, quantize
    codec: dict[str, Any]
    code_length: Optional[int] = None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("codec-table", help="closed-loop final cost by codec and code length (results/codec_table)")
    p.add_argument("--data", type=Path, default=Path("data") / "training" / "messages.parquet")
    p.add_argument("--out", type=Path, default=Path("results") / "codec_table")
    p.add_argument("--lengths", default=",".join(map(str, LENGTHS)), help="autoencoder/PCA code lengths")
    p.add_argument("--epochs", type=int, default=30, help="epochs of the per-length autoencoders")
    p.add_argument("--variants", default="paper,zero_exact",
                   help="per-length autoencoder variants: paper (plain) and/or zero_exact")
    p.add_argument("--retrain", action="store_true", help="train even if the models exist in OUT/models")
    p.add_argument("--tasks", type=int, default=len(TASK_SEEDS), help="number of random tasks")
    p.add_argument("--workers", type=int, default=2)
    p.set_defaults(func=main)


# -- scenarios ------------------------------------------------------------------------------
def task_docs(n_tasks: int) -> list[dict[str, Any]]:
    import yaml

    from cosim.resources import shipped
    from cosim.tasks import random_task

    paper = yaml.safe_load(shipped("scenario", "paper_example_n2", "scenario").read_text())
    docs = [paper]
    for seed in TASK_SEEDS[:n_tasks] if n_tasks <= len(TASK_SEEDS) else range(n_tasks):
        docs.append(random_task(seed, 2 + seed % 3, extent=20.0, duration_s=200.0))
    for d in docs:
        d["plant"] = {"model": "exact_unicycle"}  # explicit: the oracle plant, whatever the default
        d["engine"] = "inproc"
    return docs


def _run(job: tuple[dict, dict]) -> dict[str, Any]:
    from cosim.config import validate_scenario
    from cosim.engines.inproc import run_inproc

    doc, codec = job
    s = validate_scenario({**doc, "codec": codec})
    sm = run_inproc(s).summary()
    return {"task": s.name, "n": s.n, "complete": sm["complete"], "final_cost": sm["final_cost"],
            "payload_bytes": sm["payload_bytes_per_message"], "wall_time_s": sm["wall_time_s"],
            "rejected": sum(a["rejected"] for a in sm["agents"]),
            "eliminations": sum(a["eliminations"] for a in sm["agents"]),
            "time_to_1e-08": sm["time_to_cost_below"]["1e-08"]}


# -- models ---------------------------------------------------------------------------------
VARIANTS = {"paper": False, "zero_exact": True}


def _train_one(job: tuple[str, int, int, bool, str]) -> str:
    from training.dataset import load
    from training.fit import FitSettings, export, fit, with_arch

    data, k, epochs, zero_exact, out = job
    ds = load(Path(data), verify=False)  # verified once by the parent
    res = fit(ds, with_arch(FitSettings(epochs=epochs), code_length=k, zero_exact=zero_exact))
    export(res, ds, Path(out), data_path=Path(data))
    return out


def ensure_models(args: argparse.Namespace, lengths: list[int], variants: list[str]) -> dict[str, Path]:
    from training.dataset import DatasetError, load
    from training.pca import fit_and_export

    models = args.out / "models"
    paths = {f"{v}{k}": models / f"autoencoder_{v}_c{k}.json" for v in variants for k in lengths}
    paths["pca"] = models / "pca.json"
    todo = [(v, k) for v in variants for k in lengths if args.retrain or not paths[f"{v}{k}"].exists()]
    if todo or args.retrain or not paths["pca"].exists():
        try:
            ds = load(args.data)
        except DatasetError as err:
            raise ConfigError(str(err)) from None
        fit_and_export(ds, paths["pca"], data_path=args.data)
        del ds
    if todo:
        print(f"training autoencoders {todo}: {args.epochs} epochs each, {args.workers} workers")
        t0 = time.perf_counter()
        jobs = [(str(args.data), k, args.epochs, VARIANTS[v], str(paths[f"{v}{k}"])) for v, k in todo]
        run_tasks(_train_one, jobs, workers=args.workers, title="training",
                  on_result=lambda _, out: print(f"  {out} ({time.perf_counter() - t0:.0f} s)"))
    return paths


def codec_rows(paths: dict[str, Path], lengths: list[int], variants: list[str]) -> list[CodecRow]:
    from cosim.resources import root

    rows = [CodecRow("identity (full communication)", "identity", {"name": "identity"}, 40)]
    for v in variants:
        for k in lengths:
            rows.append(CodecRow(f"autoencoder {k} ({v.replace('_', '-')})", f"autoencoder {v}",
                                 {"name": "autoencoder", "model": str(paths[f"{v}{k}"])}, k))
    for k in lengths:
        rows.append(CodecRow(f"PCA {k}", "pca", {"name": "pca", "model": str(paths["pca"]), "code_length": k}, k))
    for card_path in sorted((root() / "models").glob("autoencoder*.json")):
        card = json.loads(card_path.read_text())
        k = card["architecture"]["code_length"]
        variant = "zero-exact" if card.get("zero_exact") else "paper"
        rows.append(CodecRow(f"{card_path.name} ({variant}, shipped, {card['training']['epochs']} epochs)",
                             "shipped", {"name": "autoencoder", "model": str(card_path)}, k))
    out = []
    for r in rows:
        for dtype in ("float64", "float16"):
            out.append(CodecRow(r.label, r.family, {**r.codec, "dtype": dtype}, r.code_length))
    for bits in (8, 4):
        out.append(CodecRow(f"uniform {bits}-bit", "quantize", {"name": "quantize", "bits": bits}, 40))
    return out


# -- main -----------------------------------------------------------------------------------
def _check_out(out: Path) -> None:
    """OUT is updated in place (its trained models are reused): it must be new, or written by dmpc."""
    from cosim.outputs import MANIFEST, OutputError, check_directory

    if out.is_dir() and any(out.iterdir()):
        if not (out / MANIFEST).is_file():
            raise OutputError(f"--out {str(out)!r} was not written by dmpc (it has no {MANIFEST}); "
                              "refusing to write into it")
    else:
        check_directory(out)


def main(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    try:
        lengths = [int(x) for x in args.lengths.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--lengths: expected comma-separated integers, got {args.lengths!r}") from None
    _check_out(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    if not variants or any(v not in VARIANTS for v in variants):
        raise ConfigError(f"--variants: expected a comma-separated subset of {sorted(VARIANTS)}, got {args.variants!r}")
    paths = ensure_models(args, lengths, variants)
    rows = codec_rows(paths, lengths, variants)
    docs = task_docs(args.tasks)
    jobs = [(d, r.codec) for r in rows for d in docs]
    results = run_tasks(_run, jobs, workers=args.workers, title="closed-loop runs")
    per_run = []
    for i, res in enumerate(results):
        r = rows[i // len(docs)]
        per_run.append({"codec": r.label, "family": r.family, "dtype": r.codec.get("dtype", "-"),
                        "code_length": r.code_length, **res})
    table = summarise(rows, per_run, docs)
    write_outputs(args.out, table, per_run)
    plot(args.out / "codec_table.png", table)
    meta = {"data": str(args.data), "lengths": lengths, "epochs_per_length_model": args.epochs,
            "variants": variants, "tasks": [d.get("name") for d in docs],
            "wall_time_s": time.perf_counter() - t0,
            "models": {k: str(v.relative_to(args.out)) if v.is_relative_to(args.out) else str(v)
                       for k, v in paths.items()}}
    (args.out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    mark_directory(args.out)
    print((args.out / "table.md").read_text())
    print(f"{len(jobs)} runs in {meta['wall_time_s']:.0f} s; results: {args.out}")
    return 0 if all(r["complete"] for r in per_run) else 1


def summarise(rows: list[CodecRow], per_run: list[dict], docs: list[dict]) -> list[dict[str, Any]]:
    out = []
    seen = set()
    for r in rows:
        key = (r.label, r.codec.get("dtype", "-"))
        if key in seen:
            continue
        seen.add(key)
        runs = [x for x in per_run if (x["codec"], x["dtype"]) == key]
        paper = next(x for x in runs if x["task"] == docs[0]["name"])
        rand = [x["final_cost"] for x in runs if x["task"] != docs[0]["name"]]
        rand_f = [c for c in rand if c is not None]
        out.append({
            "codec": r.label, "family": r.family, "dtype": key[1], "code_length": r.code_length,
            "bytes_per_message": paper["payload_bytes"],
            "paper_example_final_cost": paper["final_cost"],
            "paper_example_time_to_1e-08_s": paper["time_to_1e-08"],
            "random_median_final_cost": float(np.median(rand_f)) if rand_f else None,
            "random_max_final_cost": float(np.max(rand_f)) if rand_f else None,
            "random_min_final_cost": float(np.min(rand_f)) if rand_f else None,
            "all_complete": all(x["complete"] for x in runs),
            "rejected": sum(x["rejected"] for x in runs),
        })
    return out


def _fmt(x: Optional[float]) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.2e}"


def write_outputs(out: Path, table: list[dict], per_run: list[dict]) -> None:
    with (out / "table.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    with (out / "runs.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(per_run[0]))
        w.writeheader()
        w.writerows(per_run)
    lines = ["| codec | wire | bytes/msg | paper example | t(J<1e-8) paper, s | random tasks: median | min | max "
             "| complete |", "|---|---|---:|---:|---:|---:|---:|---:|:---:|"]
    for t in table:
        lines.append(f"| {t['codec']} | {t['dtype']} | {t['bytes_per_message']} | "
                     f"{_fmt(t['paper_example_final_cost'])} | {t['paper_example_time_to_1e-08_s'] or '—'} | "
                     f"{_fmt(t['random_median_final_cost'])} | "
                     f"{_fmt(t['random_min_final_cost'])} | {_fmt(t['random_max_final_cost'])} | "
                     f"{'yes' if t['all_complete'] else 'NO'} |")
    head = ("Final cost J(z(T)) as agent 0 sees it (its own view of the others' candidates), inproc engine, "
            "exact unicycle plant, T = 200 s. Random tasks: `cosim.tasks.random_task(seed, N = 2 + seed % 3)`, "
            "seeds 0-9. Costs near 1e-16 and below are at the rounding floor of the solver (J scaled by 1e7).\n\n")
    (out / "table.md").write_text(head + "\n".join(lines) + "\n")


def plot(path: Path, table: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    styles = {("autoencoder paper", "float64"): ("C0", "-o"), ("autoencoder paper", "float16"): ("C0", "--s"),
              ("autoencoder zero_exact", "float64"): ("C2", "-o"), ("autoencoder zero_exact", "float16"): ("C2", "--s"),
              ("pca", "float64"): ("C1", "-o"), ("pca", "float16"): ("C1", "--s")}
    names = {"autoencoder paper": "AE (paper)", "autoencoder zero_exact": "AE (zero-exact)", "pca": "PCA"}
    for ax, key, title in ((axes[0], "paper_example_final_cost", "paper example"),
                           (axes[1], "random_median_final_cost", "10 random tasks: median (band: min-max)")):
        for (fam, dt), (col, st) in styles.items():
            pts = sorted((t["code_length"], t) for t in table if t["family"] == fam and t["dtype"] == dt)
            ks = [k for k, _ in pts]
            ys = [t[key] or np.nan for _, t in pts]
            if not pts:
                continue
            ax.plot(ks, ys, st, color=col, label=f"{names[fam]} {dt}", mfc="none" if dt == "float16" else col)
            if key.startswith("random"):
                lo = [t["random_min_final_cost"] or np.nan for _, t in pts]
                hi = [t["random_max_final_cost"] or np.nan for _, t in pts]
                ax.fill_between(ks, lo, hi, color=col, alpha=0.08 if dt == "float16" else 0.15)
        for t in table:
            if t["family"] == "identity" and t["dtype"] == "float64":
                ax.axhline(t[key], color="k", lw=0.8, label="full communication")
            if t["family"] == "shipped":
                ze = "zero-exact" in t["codec"]
                ax.plot([t["code_length"]], [t[key]], ("*" if t["dtype"] == "float64" else "x"),
                        color="C2" if ze else "C0", ms=11, mec="k" if ze else None,
                        label=f"shipped {t['codec'].split(' ')[0]} {t['dtype']}")
        ax.axhline(1e-10, color="grey", ls=":", lw=0.8, label="bar 1e-10 (float64) / 2e-10 (float16)")
        ax.axhline(2e-10, color="grey", ls=":", lw=0.8)
        ax.set(xlabel="code length", yscale="log", title=title, xticks=sorted({t["code_length"] for t in table
                                                                               if t["family"] == "pca"}))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("final cost")
    axes[1].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
