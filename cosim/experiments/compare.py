"""Side-by-side runs of one scenario under several message treatments.

Two named experiments share this module:

- ``dmpc experiment example`` (paper section 5.1, figure of the exemplary task):
  the paper's two-robot example with full communication (FC) and reduced
  communication (RC) by the shipped autoencoder (zero-exact, the default) and by
  the paper's plain autoencoder, each code as float64 and float16. It is what
  ``make demo`` runs, on the default plant (the kinematic FMU).
- ``dmpc experiment horizon`` (paper section 5.2, the six-robot parallel parking
  with plant-model mismatch): FC with H = 20, the autoencoders' 10 values per
  message, and the naive reduction to the same message size — H = 5 at
  δt = 0.25 s (same sampling, a quarter of the look-ahead) and H = 5 at δt = 1 s
  (the same look-ahead, coarser) — plus PCA with 10 components, the linear
  baseline the paper does not have.

Each writes ``table.md``, ``table.csv``, ``cost.png``, ``output_error.png``,
``trajectories.png`` and ``meta.json`` to OUT (default ``results/<name>``).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from cosim.config import scenario_file
from cosim.experiments.batch import Outcome, fmt, markdown_table, run_batch
from cosim.summary import time_below

PAPER_AE = "configs/models/autoencoder_paper.json"  # the plain network; the default is zero-exact
FC = {"codec": {"name": "identity"}}
RC_ZERO_EXACT = {"codec": {"name": "autoencoder"}}
RC_PAPER = {"codec": {"name": "autoencoder", "model": PAPER_AE}}


def _f16(case: dict) -> dict:
    return {"codec": {**case["codec"], "dtype": "float16"}}


@dataclass(frozen=True)
class Comparison:
    """A named experiment: a scenario, the cases (label -> scenario changes), a caption."""

    scenario: str
    cases: dict[str, dict]
    caption: str
    help: str


EXPERIMENTS = {
    "example": Comparison("paper_example_n2", {
        "FC": FC,
        "RC autoencoder (zero-exact)": RC_ZERO_EXACT,
        "RC autoencoder (zero-exact), float16": _f16(RC_ZERO_EXACT),
        "RC autoencoder (paper)": RC_PAPER,
        "RC autoencoder (paper), float16": _f16(RC_PAPER),
    }, "The paper's exemplary two-robot task (section 5.1), full vs autoencoder-reduced communication",
       "FC vs RC on the paper's two-robot example"),
    "horizon": Comparison("parallel_parking_6", {
        "FC, H=20": FC,
        "RC autoencoder (paper), H=20": RC_PAPER,
        "RC autoencoder (zero-exact), H=20": RC_ZERO_EXACT,
        "RC PCA 10, H=20": {"codec": {"name": "pca", "code_length": 10}},
        "FC, H=5, δt=0.25 s": {**FC, "controller": {"horizon": 5}},
        "FC, H=5, δt=1 s": {**FC, "controller": {"horizon": 5, "dt": 1.0}},
    }, "Six-robot parallel parking with plant-model mismatch (multibody plant, PI wheel loops), "
       "full communication vs reduced messages: learned codes or a shorter horizon",
       "learned codes vs a shorter horizon on six-robot parallel parking"),
}


def register(sub: argparse._SubParsersAction) -> None:
    for name, exp in EXPERIMENTS.items():
        p = sub.add_parser(name, help=f"{exp.help} (results/{name})")
        p.add_argument("--scenario", default=exp.scenario,
                       help=f"scenario file or shipped scenario name (default: {exp.scenario})")
        p.add_argument("--duration", type=float, default=None, help="override duration_s")
        p.add_argument("--out", type=Path, default=Path("results") / name)
        p.add_argument("--workers", type=int, default=2)
        p.add_argument("--force", action="store_true", help="replace an earlier result of dmpc at --out")
        p.set_defaults(func=main, comparison=name)


def jobs(exp: Comparison, scenario: str | Path, duration: float | None) -> list[tuple[str, dict]]:
    base = yaml.safe_load(scenario_file(scenario).read_text())
    if duration is not None:
        base["duration_s"] = duration
    out = []
    for label, change in exp.cases.items():
        doc = {**base, **{k: v for k, v in change.items() if k != "controller"}}
        doc["controller"] = {**base.get("controller", {}), **change.get("controller", {})}
        out.append((label, doc))
    return out


def main(args: argparse.Namespace) -> int:
    from cosim.outputs import atomic_directory, check_directory

    exp = EXPERIMENTS[args.comparison]
    check_directory(args.out, args.force)  # before hours of runs, not after
    t0 = time.perf_counter()
    results = run_batch(jobs(exp, args.scenario, args.duration), args.workers, f"{args.comparison} cases")
    with atomic_directory(args.out, args.force) as tmp:
        rows = table_rows(results)
        write_tables(tmp, rows, exp.caption)
        plot_series(tmp / "cost.png", results, "cost", "cost J (agent 0's view)")
        plot_series(tmp / "output_error.png", results, "output_error", "output error Δy in m, rad")
        plot_paths(tmp / "trajectories.png", results)
        meta = {"scenario": str(args.scenario), "duration_s": args.duration,
                "wall_time_s": time.perf_counter() - t0, "cases": exp.cases}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2, ensure_ascii=False) + "\n")
    print((args.out / "table.md").read_text())
    return 0 if all(r.summary["complete"] for r in results) else 1


def table_rows(results: list[Outcome]) -> list[dict]:
    rows = []
    for r in results:
        sm = r.summary
        rows.append({
            "case": r.label,
            "bytes_per_message": sm["payload_bytes_per_message"],
            "final_cost": sm["final_cost"],
            "final_output_error": float(r.output_error[-1]),
            "max_final_position_error_m": max(sm["final_position_error_m"]),
            "time_to_cost_below_1e-4_s": sm["time_to_cost_below"]["0.0001"],
            "time_to_cost_below_1e-8_s": sm["time_to_cost_below"]["1e-08"],
            "time_to_output_error_below_1e-2_s": time_below(r.output_error, 1e-2, r.dt),
            "complete": sm["complete"],
        })
    return rows


def write_tables(out: Path, rows: list[dict], caption: str) -> None:
    with (out / "table.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    header = ["case", "bytes/msg", "final J", "final Δy", "max position error, m",
              "t(J<1e-4), s", "t(J<1e-8), s", "t(Δy<1e-2), s"]
    cells = [[r["case"], r["bytes_per_message"], fmt(r["final_cost"]), fmt(r["final_output_error"]),
              fmt(r["max_final_position_error_m"]), fmt(r["time_to_cost_below_1e-4_s"], "g"),
              fmt(r["time_to_cost_below_1e-8_s"], "g"), fmt(r["time_to_output_error_below_1e-2_s"], "g")]
             for r in rows]
    head = f"{caption}; inproc engine. Times are when the quantity falls below the threshold for good.\n\n"
    (out / "table.md").write_text(head + markdown_table(header, cells))


def _styles(i: int) -> dict:
    return {"lw": 1.6, "ls": ("-", ":", "--", "-.", "-", "--")[i % 6]}


def plot_series(path: Path, results: list[Outcome], attr: str, ylabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for i, r in enumerate(results):
        y = getattr(r, attr)
        t = r.t_cost if attr == "cost" else r.t_poses
        ax.semilogy(t, np.maximum(y, 1e-300), label=r.label, **_styles(i))
    ax.set_xlabel("time in s")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_paths(path: Path, results: list[Outcome]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 3
    rows = (len(results) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.8 * rows), squeeze=False, sharex=True, sharey=True)
    for ax, r in zip(axes.flat, results):
        for i in range(r.poses.shape[1]):
            ax.plot(r.poses[:, i, 0], r.poses[:, i, 1], lw=1.0)
            ax.plot(*r.poses[0, i, :2], "o", ms=3, color="0.5")
            ax.plot(*r.poses[-1, i, :2], "x", ms=5, color="k")
        ax.set_title(r.label, fontsize=8)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(results):]:
        ax.axis("off")
    fig.supxlabel("x in m")
    fig.supylabel("y in m")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
