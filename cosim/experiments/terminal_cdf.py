"""``dmpc experiment terminal-cdf``: the terminal y^R deviation of paper section 5.1 as an empirical CDF.

The paper's terminal test: 120 random formation tasks, 40 for each N = 2..4, centre
start and goal uniform in [-2, 2)² (start heading uniform in [-π, π)), desired
heading θ̂_d = 0, T = 300 s, no plant-model mismatch. The y^R axis is that of the
paper's reference frame K_R (section 3.1, eq. 5): the inertial frame rotated by
θ̂_d, so y^R is lateral to the desired heading, the direction a nonholonomic
robot controls worst. A robot's deviation is |y_i^R(T) − y_{i,d}^R|, its position
error projected on that axis (:func:`frame_deviation`); every robot enters the
CDF, the virtual leader does not. The tasks come from :func:`cosim.tasks.random_task`
with extent 2 m and the goal heading then set to 0. Standard (issue 10 item 4): FC
and the zero-exact autoencoder put every robot within 1e-4 m.

``--quick``: one task for each of N = 2, 3, T = 50 s. Writes ``table.md``,
``table.csv``, ``deviations.csv`` (one row per robot and codec), ``cdf.png`` (step
CDFs, log x) and ``meta.json`` to OUT (default ``results/terminal_cdf``); docs/results.md.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.experiments.batch import Outcome, fmt, markdown_table
from cosim.experiments.final_cost import CODECS, TaskSet, add_options, run_experiment, task_set, write_csv, write_meta

#: every robot of these codecs within this lateral distance of its goal, m (issue 10 item 4)
BOUND_M = 1e-4
STANDARD_CODECS = ("FC", "RC autoencoder (zero-exact)")
#: the paper's reading of its CDF figure (section 5.1 text; the figure has no printed values)
PAPER = {"FC": "significantly lower than RC", "RC autoencoder (paper)": "far below 1 mm, reliably"}


@dataclass(frozen=True)
class TerminalTasks(TaskSet):
    """The paper's terminal tasks: θ̂_d = 0 on a 4 m × 4 m region, seeds apart from final-cost's."""

    sizes: tuple[int, ...] = (2, 3, 4)
    extent: float = 2.0
    duration_s: float = 300.0
    seed_base: int = 10_000

    def docs(self) -> list[dict[str, Any]]:
        docs = super().docs()
        for d in docs:
            d["formation"]["goal"]["theta"] = 0.0  # θ̂_d = 0 (section 5.1)
        return docs


FULL = TerminalTasks()
QUICK = TerminalTasks(sizes=(2, 3), per_n=1, duration_s=50.0)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("terminal-cdf", help="CDF of every robot's final lateral (y^R) deviation, per codec "
                                            "(results/terminal_cdf)")
    add_options(p, "terminal_cdf")
    p.set_defaults(func=main)


def frame_deviation(z_end: np.ndarray, doc: dict) -> np.ndarray:
    """|x_i^R(T) − x_{i,d}^R|, |y_i^R(T) − y_{i,d}^R| per robot, (N, 2): the position error rotated into K_R
    (eq. 5); column 1 is the lateral deviation."""
    from agents.formation import FormationTask

    g = doc["formation"]["goal"]
    task = FormationTask((g["x"], g["y"], g["theta"]), np.asarray(doc["formation"]["offsets"], dtype=float))
    err = z_end[:, :2] - task.desired_poses()[:, :2]
    th = g["theta"]
    c, s = math.cos(th), math.sin(th)
    return np.abs(np.column_stack([c * err[:, 0] + s * err[:, 1], -s * err[:, 0] + c * err[:, 1]]))


def empirical_cdf(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values x and F(x) = (number of values ≤ x) / n at each of them."""
    x = np.sort(np.asarray(values, dtype=float))
    return x, np.arange(1, len(x) + 1) / len(x)


def deviation_rows(results: list[Outcome], docs: list[dict]) -> list[dict[str, Any]]:
    rows = []
    for r, doc in zip(results, [d for d in docs for _ in CODECS]):
        dev = frame_deviation(r.poses[-1], doc)
        for i, (ex, ey) in enumerate(dev):
            rows.append({"codec": r.label.split("|")[0], "n": len(doc["robots"]), "task": doc["name"], "robot": i,
                         "y_deviation_m": float(ey), "x_deviation_m": float(ex), "complete": r.summary["complete"]})
    return rows


def summarise(rows: list[dict]) -> list[dict[str, Any]]:
    """Per codec: quantiles of the lateral deviations, the share within 1e-4 m and 1 mm, the standard."""
    out = []
    for label in CODECS:
        mine = [r for r in rows if r["codec"] == label]
        dev = np.array([r["y_deviation_m"] for r in mine])
        complete = all(r["complete"] for r in mine)
        verdict = "PASS" if complete and dev.max() <= BOUND_M else "FAIL"
        out.append({"codec": label, "robots": len(dev), "median_m": float(np.median(dev)),
                    "p90_m": float(np.quantile(dev, 0.9)), "max_m": float(dev.max()),
                    "within_1e-4_m": float(np.mean(dev <= BOUND_M)), "within_1e-3_m": float(np.mean(dev <= 1e-3)),
                    "max_x_deviation_m": max(r["x_deviation_m"] for r in mine), "all_complete": complete,
                    "standard": verdict if label in STANDARD_CODECS else "", "paper": PAPER.get(label, "")})
    return out


def report(table: list[dict], ts: TaskSet, wall_time_s: float, quick: bool) -> str:
    head = (f"Final lateral deviation |y^R_i(T) − y^R_i,d| of every robot (K_R: the frame of the desired heading "
            f"θ̂_d = 0), {ts.per_n} random task{'s' if ts.per_n > 1 else ''} for each N = "
            f"{', '.join(map(str, ts.sizes))}, centre start and goal in [-{ts.extent:g}, {ts.extent:g})², "
            f"T = {ts.duration(ts.sizes[0]):g} s, exact unicycle plant"
            f"{'; QUICK variant, not the paper test set' if quick else ''}. Standard: FC and the zero-exact "
            f"autoencoder all ≤ {BOUND_M:g} m. The deviation along the heading (x^R) is shown beside it: its "
            f"weight is quartic (stage cost, eq. 8-11), so it settles higher. {wall_time_s:.1f} s wall time.\n\n")
    cells = [[t["codec"], t["robots"], fmt(t["median_m"]), fmt(t["p90_m"]), fmt(t["max_m"]),
              f"{100 * t['within_1e-4_m']:.1f}", f"{100 * t['within_1e-3_m']:.1f}", fmt(t["max_x_deviation_m"]),
              t["standard"] or "—", t["paper"] or "—"] for t in table]
    header = ["codec", "robots", "median, m", "90 %, m", "max, m", "% ≤ 1e-4 m", "% ≤ 1e-3 m",
              "max x^R deviation, m", f"standard (max ≤ {BOUND_M:g} m)", "paper (figure, text)"]
    return head + markdown_table(header, cells)


def plot_cdf(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for i, label in enumerate(CODECS):
        x, f = empirical_cdf([r["y_deviation_m"] for r in rows if r["codec"] == label])
        x = np.maximum(x, 1e-16)  # an exact zero has no place on a log axis
        ax.step(np.concatenate([[x[0]], x]), np.concatenate([[0.0], f]), where="post", color=f"C{i}",
                ls=("-", ":", "--", "-.", "-")[i], label=label)
    ax.axvline(BOUND_M, color="grey", lw=0.8, ls=":", label=f"standard {BOUND_M:g} m")
    ax.axvline(1e-3, color="k", lw=0.8, ls=":", label="1 mm")
    ax.set(xscale="log", ylim=(0, 1.02), xlabel="final deviation in y^R in m", ylabel="empirical CDF")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    from cosim.outputs import atomic_directory

    ts = task_set(args, FULL, QUICK)
    docs, results, wall = run_experiment(args, ts, "terminal-cdf runs")
    rows = deviation_rows(results, docs)
    table = summarise(rows)
    with atomic_directory(args.out, args.force) as tmp:
        write_csv(tmp / "deviations.csv", rows)
        write_csv(tmp / "table.csv", table)
        (tmp / "table.md").write_text(report(table, ts, wall, args.quick))
        plot_cdf(tmp / "cdf.png", rows)
        write_meta(tmp, ts, wall, args.quick, {"runs": len(results), "robots_per_codec": table[0]["robots"]})
    print((args.out / "table.md").read_text())
    print(f"{len(results)} runs in {wall:.1f} s wall time; results: {args.out}")
    return 0 if all(r.summary["complete"] for r in results) else 1
