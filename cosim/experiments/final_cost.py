"""``dmpc experiment final-cost``: the final-cost table of paper section 5.1 over random tasks.

The paper's test set: 200 random formation tasks, 40 for each N = 2..6; centre
start and goal uniform in [-20, 20)² × [-π, π), robots at their desired placement
around the start centre plus Gaussian noise of 1e-4 m / 1e-4 rad
(:func:`cosim.tasks.random_task`, which draws exactly that; the paper does not
print the formation shapes, ours are offsets on a 1 m circle), simulated for
T = 200 s (N ≤ 4), 300 s (N = 5) and 450 s (N = 6) without plant-model mismatch
(the exact unicycle plant). Every task runs with each codec of :data:`CODECS`:
full communication (FC), the paper's plain autoencoder, the zero-exact
autoencoder, FC sent as float16, and PCA with 10 components. The table gives the
average, lowest and highest final cost J(z(T)) (as agent 0 sees it) overall and
per N, the paper's numbers beside it (its table "Comparison of the optimal cost
values", FC and RC only) and the standards of :data:`STANDARDS` as PASS/FAIL.

``--quick`` is a smoke test of the whole path in well under a minute: one task
for each of N = 2, 3 on a 4 m × 4 m region (so that T = 50 s is enough to
converge). Writes ``table.md``, ``table.csv``, ``runs.csv``, ``final_costs.png``,
``cost.png`` and ``trajectories.png`` (the first task with every codec) and
``meta.json`` to OUT (default ``results/final_cost``); docs/results.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Optional

import numpy as np

from cosim.experiments.batch import Outcome, fmt, markdown_table, run_batch

#: codec label -> the scenario's ``codec`` section (models by their shipped names, configs/models/)
CODECS = {
    "FC": {"name": "identity"},
    "RC autoencoder (paper)": {"name": "autoencoder", "model": "autoencoder_paper"},
    "RC autoencoder (zero-exact)": {"name": "autoencoder", "model": "autoencoder"},
    "FC float16": {"name": "identity", "dtype": "float16"},
    "RC PCA 10": {"name": "pca", "model": "pca", "code_length": 10},
}

#: the paper's final-cost table (section 5.1): codec label -> (average, lowest, highest); None: "< 1e-16"
PAPER = {"FC": (2.5709e-15, None, 1.964e-13), "RC autoencoder (paper)": (6.7161e-10, 1.3425e-10, 4.3815e-9)}

#: (codec label, statistic, bound) over the whole test set; issue 10 item 3 (the paper's values rounded)
STANDARDS = (("FC", "average", 1e-15), ("FC", "highest", 1e-13), ("RC autoencoder (zero-exact)", "average", 1e-15),
             ("RC autoencoder (paper)", "average", 6.7e-10), ("RC autoencoder (paper)", "highest", 4.4e-9))


@dataclass(frozen=True)
class TaskSet:
    """Which random tasks: sizes, tasks per size, region half-width, duration per N (None: the paper's)."""

    sizes: tuple[int, ...] = (2, 3, 4, 5, 6)
    per_n: int = 40
    extent: float = 20.0  # centre start and goal in [-extent, extent)² (paper section 5.1: 20 m)
    duration_s: Optional[float] = None
    seed_base: int = 0

    def duration(self, n: int) -> float:
        """T of the paper (section 5.1): 200 s for N ≤ 4, 300 s for N = 5, 450 s for N = 6."""
        if self.duration_s is not None:
            return self.duration_s
        return 200.0 if n <= 4 else 300.0 if n == 5 else 450.0

    def docs(self) -> list[dict[str, Any]]:
        """One raw scenario per task; task j of size N has seed seed_base + 100 N + j."""
        from cosim.tasks import random_task

        out = []
        for n in self.sizes:
            for j in range(self.per_n):
                doc = random_task(self.seed_base + 100 * n + j, n, extent=self.extent, duration_s=self.duration(n))
                doc["plant"] = {"model": "exact_unicycle"}  # no plant-model mismatch (section 5.1)
                out.append(doc)
        return out


FULL = TaskSet()
QUICK = TaskSet(sizes=(2, 3), per_n=1, extent=2.0, duration_s=50.0)


def add_options(p: argparse.ArgumentParser, name: str) -> None:
    """The options every random-task experiment shares."""
    p.add_argument("--quick", action="store_true", help="a small, short variant (seconds, not hours)")
    p.add_argument("--out", type=Path, default=Path("results") / name)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--force", action="store_true", help="replace an earlier result of dmpc at --out")
    p.add_argument("--per-n", type=int, default=None, help="tasks per N instead of the paper's (or quick's)")
    p.add_argument("--sizes", default=None, help="formation sizes N, comma-separated, instead of the paper's")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("final-cost", help="final cost over the paper's 200 random tasks, per codec and N "
                                          "(results/final_cost)")
    add_options(p, "final_cost")
    p.set_defaults(func=main)


def task_set(args: argparse.Namespace, full: TaskSet, quick: TaskSet) -> TaskSet:
    """The task set the options ask for: full or quick, with --per-n and --sizes applied."""
    from cosim.config import ConfigError

    ts = quick if args.quick else full
    if args.per_n is not None:
        if not 1 <= args.per_n <= 100:  # task j of size N has seed 100 N + j: at most 100 per N
            raise ConfigError(f"--per-n: expected 1 to 100 tasks per N, got {args.per_n}")
        ts = replace(ts, per_n=args.per_n)
    if args.sizes is not None:
        try:
            sizes = tuple(int(x) for x in args.sizes.split(",") if x.strip())
        except ValueError:
            raise ConfigError(f"--sizes: expected comma-separated integers, got {args.sizes!r}") from None
        if not sizes or min(sizes) < 2:
            raise ConfigError(f"--sizes: expected formation sizes N ≥ 2, got {args.sizes!r}")
        ts = replace(ts, sizes=sizes)
    return ts


def codec_jobs(docs: list[dict]) -> list[tuple[str, dict]]:
    """(codec label|task name, scenario) for every codec and task, task-major."""
    return [(f"{label}|{d['name']}", {**d, "codec": codec}) for d in docs for label, codec in CODECS.items()]


def run_experiment(args: argparse.Namespace, ts: TaskSet, title: str) -> tuple[list[dict], list[Outcome], float]:
    """Check OUT, run every task with every codec; the tasks, outcomes (job order) and wall time in s."""
    from cosim.outputs import check_directory

    check_directory(args.out, args.force)  # before hours of runs, not after
    t0 = time.perf_counter()
    docs = ts.docs()
    # the largest formations first (docs ascend in N), so no long run is left alone at the end
    results = run_batch(codec_jobs(docs)[::-1], args.workers, title)[::-1]
    return docs, results, time.perf_counter() - t0


def write_meta(out: Path, ts: TaskSet, wall_time_s: float, quick: bool, extra: dict) -> None:
    meta = {"quick": quick, "sizes": list(ts.sizes), "tasks_per_n": ts.per_n, "extent_m": ts.extent,
            "duration_s": {n: ts.duration(n) for n in ts.sizes}, "codecs": CODECS, "wall_time_s": wall_time_s,
            **extra}
    (out / "meta.json").write_text(json.dumps(meta, indent=2, ensure_ascii=False) + "\n")


def write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main(args: argparse.Namespace) -> int:
    from cosim.experiments.compare import plot_paths, plot_series
    from cosim.outputs import atomic_directory

    ts = task_set(args, FULL, QUICK)
    docs, results, wall = run_experiment(args, ts, "final-cost runs")
    runs = [run_row(r, d) for r, d in zip(results, [d for d in docs for _ in CODECS])]
    table = summarise(runs)
    example = [replace(r, label=r.label.split("|")[0]) for r in results[: len(CODECS)]]  # the first task
    with atomic_directory(args.out, args.force) as tmp:
        write_csv(tmp / "runs.csv", runs)
        write_csv(tmp / "table.csv", table)
        (tmp / "table.md").write_text(report(table, ts, wall, args.quick))
        plot_final_costs(tmp / "final_costs.png", runs, ts.sizes)
        plot_series(tmp / "cost.png", example, "cost", f"cost J (agent 0's view), task {docs[0]['name']}")
        plot_paths(tmp / "trajectories.png", example)
        write_meta(tmp, ts, wall, args.quick, {"runs": len(runs), "example_task": docs[0]["name"]})
    print((args.out / "table.md").read_text())
    print(f"{len(runs)} runs in {wall:.1f} s wall time; results: {args.out}")
    return 0 if all(r["complete"] for r in runs) else 1


def run_row(r: Outcome, doc: dict) -> dict[str, Any]:
    sm = r.summary
    return {"codec": r.label.split("|")[0], "n": len(doc["robots"]), "task": doc["name"], "seed": doc["seed"],
            "duration_s": doc["duration_s"], "bytes_per_message": sm["payload_bytes_per_message"],
            "final_cost": sm["final_cost"], "time_to_cost_below_1e-8_s": sm["time_to_cost_below"]["1e-08"],
            "max_final_position_error_m": max((e for e in sm["final_position_error_m"] if e is not None),
                                              default=None),
            "complete": sm["complete"], "wall_time_s": sm["wall_time_s"]}


def statistics(costs: list[Optional[float]]) -> dict[str, Any]:
    """Average, lowest and highest of the finite final costs, and how many runs have none."""
    ok = np.array([c for c in costs if c is not None], dtype=float)
    stat = {"average": float(ok.mean()), "lowest": float(ok.min()), "highest": float(ok.max())} if len(ok) else \
        {"average": None, "lowest": None, "highest": None}
    return {"runs": len(costs), "incomplete": len(costs) - len(ok), **stat}


def summarise(runs: list[dict]) -> list[dict[str, Any]]:
    """One row per codec and N, then per codec over all N, the paper's numbers beside the overall rows."""
    rows = []
    sizes = sorted({r["n"] for r in runs})
    for label in CODECS:
        mine = [r for r in runs if r["codec"] == label]
        for n in [*sizes, "all"]:
            sel = [r["final_cost"] if r["complete"] else None for r in mine if n == "all" or r["n"] == n]
            paper = PAPER.get(label) if n == "all" else None
            rows.append({"codec": label, "n": n, "bytes_per_message": mine[0]["bytes_per_message"],
                         **statistics(sel),
                         **{f"paper_{k}": paper[i] if paper else None
                            for i, k in enumerate(("average", "lowest", "highest"))}})
    return rows


def verdicts(table: list[dict]) -> list[dict[str, Any]]:
    """Each standard on the overall rows: the measured value and PASS/FAIL (FAIL too if a run is incomplete)."""
    overall = {r["codec"]: r for r in table if r["n"] == "all"}
    out = []
    for label, stat, bound in STANDARDS:
        row = overall[label]
        value = row[stat]
        ok = value is not None and value <= bound and row["incomplete"] == 0
        out.append({"codec": label, "statistic": stat, "bound": bound, "value": value, "pass": ok})
    return out


def _paper_cell(row: dict, key: str) -> str:
    if row["n"] != "all" or row["codec"] not in PAPER:
        return ""
    value = row[f"paper_{key}"]
    return "< 1e-16" if value is None else fmt(value, ".4g")


def report(table: list[dict], ts: TaskSet, wall_time_s: float, quick: bool) -> str:
    runs = sum(r["runs"] for r in table if r["n"] == "all")
    head = (f"Final cost J(z(T)) as agent 0 sees it, {ts.per_n} random task{'s' if ts.per_n > 1 else ''} "
            f"for each N = {', '.join(map(str, ts.sizes))} (centre start and goal in "
            f"[-{ts.extent:g}, {ts.extent:g})² × [-π, π), "
            f"T = {', '.join(f'{ts.duration(n):g}' for n in ts.sizes)} s), exact unicycle plant, inproc engine"
            f"{'; QUICK variant, not the paper test set' if quick else ''}. "
            f"{runs} runs in {wall_time_s:.1f} s wall time.\n\n")
    cells = [[r["codec"], r["n"], r["bytes_per_message"], r["runs"] - r["incomplete"], fmt(r["average"]),
              fmt(r["lowest"]), fmt(r["highest"]), _paper_cell(r, "average"), _paper_cell(r, "lowest"),
              _paper_cell(r, "highest")] for r in table]
    text = head + markdown_table(["codec", "N", "bytes/msg", "complete runs", "average", "lowest", "highest",
                                  "paper average", "paper lowest", "paper highest"], cells)
    std = [[v["codec"], v["statistic"], f"≤ {v['bound']:.2g}", fmt(v["value"]), "PASS" if v["pass"] else "FAIL"]
           for v in verdicts(table)]
    return text + "\n## Standards (all N)\n\n" + markdown_table(["codec", "statistic", "bound", "measured",
                                                                 "verdict"], std)


def plot_final_costs(path: Path, runs: list[dict], sizes: tuple[int, ...]) -> None:
    """Every run's final cost against N, one column of points per codec, the paper's averages as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.4))
    width = 0.8 / len(CODECS)
    for i, label in enumerate(CODECS):
        for n in sizes:
            ys = [r["final_cost"] for r in runs if r["codec"] == label and r["n"] == n and r["final_cost"] is not None]
            xs = n - 0.4 + width * (i + 0.5) + np.zeros(len(ys))
            ax.plot(xs, np.maximum(ys, 1e-20), "o", ms=3, alpha=0.6, color=f"C{i}",
                    label=label if n == sizes[0] else None)
    for label, (avg, _, _) in PAPER.items():
        ax.axhline(avg, color=f"C{list(CODECS).index(label)}", ls=":", lw=1, label=f"paper average, {label}")
    ax.set(yscale="log", xlabel="formation size N", ylabel="final cost J(z(T))", xticks=list(sizes))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
