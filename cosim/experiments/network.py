"""``dmpc experiment network``: what compression buys on a constrained network.

The paper's embedded-hardware experiments (section 5.4: four robots parallel
parking, T = 200 s, Wi-Fi, p̄ = 3 and 10, waiting / not waiting) rerun on the
emulated network, plus two sweeps the paper could not run:

- ``table``: full communication (FC) vs the autoencoder (RC) × wait / no-wait ×
  p̄ = 3 / 10 over one network profile (default ``congested_wifi``): received
  messages in %, emulated runtime, final cost (paper tables 3 and 4);
- ``capacity``: a shared half-duplex medium of capacity C (100 µs airtime
  overhead per packet, unicast copy per receiver), p̄ = 10, no-wait: received
  fraction and final cost against C for FC, RC (float64 and float16 codes) and
  the naive H = 5 (the sweep spec ``configs/sweeps/capacity.yaml``);
- ``loss``: Bernoulli loss against the final cost, FC and RC, p̄ = 3, no-wait
  (``configs/sweeps/loss.yaml``).

The two sweeps run as ``dmpc sweep capacity`` / ``dmpc sweep loss`` too (docs/sweeps.md:
one Parquet table, cached runs); here they become the figures of this experiment.

All runs use the inproc engine, whose in-memory bus runs the same link models
as the DDS transport on virtual time (computation takes no time there, so
these results isolate the network; ``dmpc run`` with ``engine: dds`` measures
both). Writes ``table.md``, ``runs.csv``, ``capacity.png``, ``loss.png`` and
``meta.json`` to OUT (default ``results/network``).
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import time
from pathlib import Path

import yaml

from cosim.config import ConfigError, network_mapping, scenario_file
from cosim.experiments.batch import Outcome, fmt, markdown_table, run_batch

#: codec cases of the table: label -> scenario changes
CODECS = {
    "FC": {"codec": {"name": "identity"}},
    "RC": {"codec": {"name": "autoencoder"}},
    "RC float16": {"codec": {"name": "autoencoder", "dtype": "float16"}},
    "FC H=5": {"codec": {"name": "identity"}, "controller": {"horizon": 5}},
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("network", help="FC vs RC over emulated Wi-Fi, capacity and loss sweeps (results/network)")
    p.add_argument("--scenario", default="parallel_parking_4", help="scenario file or shipped name (default: parallel_parking_4)")
    p.add_argument("--profile", default="congested_wifi", help="network profile of the table (configs/networks)")
    p.add_argument("--duration", type=float, default=None, help="override duration_s")
    p.add_argument("--parts", default="table,capacity,loss", help="which parts to run")
    p.add_argument("--out", type=Path, default=Path("results") / "network")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--force", action="store_true", help="replace an earlier result of dmpc at --out")
    p.set_defaults(func=main)


def _doc(base: dict, codec: str, iterations: int, policy: str, network: dict) -> dict:
    change = CODECS[codec]
    return {**base, "codec": change["codec"], "policy": {"name": policy}, "network": network,
            "controller": {**base.get("controller", {}), "iterations": iterations, **change.get("controller", {})}}


def _spec(part: str):
    """The shipped sweep spec of a part and its base file (configs/sweeps/PART.yaml)."""
    from cosim.sweeps.spec import load_spec, spec_file

    return load_spec(spec_file(part))


def _medium(capacity_kbps: float) -> dict:
    """The capacity spec's network (configs/sweeps/capacity.yaml) at capacity C: a shared medium for the
    candidates (poses and inputs on a link of their own: the sweep isolates what the candidates' size does)."""
    net = copy.deepcopy(_spec("capacity")[0].set["network"])
    net["shared_medium"]["capacity_kbps"] = capacity_kbps
    return net


def _spec_jobs(part: str, base_file: Path, overrides: list[str]) -> list[tuple[str, dict]]:
    """The runs of a part's sweep spec on ``base_file``, labelled 'part|codec|p̄|policy|x'."""
    from cosim.sweeps.spec import points

    spec = _spec(part)[0]
    spec = spec.model_copy(update={"set": spec.overrides + overrides})
    axis = next(k for k in spec.grid if k != "codec")
    out = []
    for pt in points(spec, base_file):
        s = pt.scenario
        label = f"{part}|{pt.values['codec']}|{s.controller.iterations}|{s.policy.name}|{pt.values[axis]}"
        out.append((label, s.model_dump(mode="json")))
    return out


def jobs(base: dict, profile: dict, parts: list[str], base_file: Path, overrides: list[str]) -> list[tuple[str, dict]]:
    """(label, scenario) pairs; labels are 'part|codec|p̄|policy|x'."""
    out = []
    if "table" in parts:
        for codec in ("FC", "RC"):
            for iters in (3, 10):
                for policy in ("no-wait", "wait"):
                    out.append((f"table|{codec}|{iters}|{policy}|{profile['name']}",
                                _doc(base, codec, iters, policy, profile)))
    for part in ("capacity", "loss"):
        if part in parts:
            out += _spec_jobs(part, base_file, overrides)
    return out


def main(args: argparse.Namespace) -> int:
    from cosim.outputs import atomic_directory, check_directory

    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    if not parts or any(p not in ("table", "capacity", "loss") for p in parts):
        raise ConfigError(f"--parts: expected a subset of table,capacity,loss, got {args.parts!r}")
    profile = network_mapping(args.profile)
    base_file = scenario_file(args.scenario)
    base = yaml.safe_load(base_file.read_text())
    overrides = [] if args.duration is None else [f"duration_s={args.duration}"]
    if args.duration is not None:
        base["duration_s"] = args.duration
    check_directory(args.out, args.force)  # before hours of runs, not after
    t0 = time.perf_counter()
    results = run_batch(jobs(base, profile, parts, base_file, overrides), args.workers, "network runs")
    rows = [row(r) for r in results]
    with atomic_directory(args.out, args.force) as tmp:
        write_runs(tmp / "runs.csv", rows)
        (tmp / "table.md").write_text(report(rows, args.profile))
        if "capacity" in parts:
            plot_sweep(tmp / "capacity.png", rows, "capacity", "shared-medium capacity in kbit/s")
        if "loss" in parts:
            plot_sweep(tmp / "loss.png", rows, "loss", "Bernoulli loss probability")
        meta = {"scenario": str(args.scenario), "profile": args.profile, "parts": parts,
                "duration_s": base["duration_s"], "wall_time_s": time.perf_counter() - t0}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    print((args.out / "table.md").read_text())
    return 0


def row(r: Outcome) -> dict:
    part, codec, iters, policy, x = r.label.split("|")
    sm = r.summary
    return {
        "part": part, "codec": codec, "iterations": int(iters), "policy": policy, "x": x,
        "bytes_per_message": sm["payload_bytes_per_message"],
        "received_percent": 100.0 * (sm["received_fraction"] or 0.0),
        "deadline_misses": sum(a["deadline_misses"] for a in sm["agents"]),
        "resends": sum(a["resends"] for a in sm["agents"]),
        "emulated_runtime_s": sm["emulated_runtime_s"],
        "final_cost": sm["final_cost"],
        "time_to_cost_below_1e-8_s": sm["time_to_cost_below"]["1e-08"],
        "final_output_error": float(r.output_error[-1]),
        "complete": sm["complete"],
    }


def write_runs(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def report(rows: list[dict], profile: str) -> str:
    text = []
    table = [r for r in rows if r["part"] == "table"]
    if table:
        text.append(f"## Paper tables 3 and 4 on the emulated `{profile}` network\n\n"
                    "Four robots parallel parking, T = 200 s, multibody plant; inproc engine, "
                    "candidates through the emulated links on virtual time.\n\n")
        cells = [[f"{r['codec']} ({'waiting' if r['policy'] == 'wait' else 'not waiting'})", r["iterations"],
                  r["bytes_per_message"], f"{r['received_percent']:.2f}", f"{r['emulated_runtime_s']:.2f}",
                  fmt(r["final_cost"]), fmt(r["time_to_cost_below_1e-8_s"], "g"), r["deadline_misses"],
                  r["resends"]] for r in table]
        text.append(markdown_table(["type", "p̄", "bytes/msg", "received %", "runtime, s", "final J",
                                    "t(J<1e-8), s", "deadline misses", "re-sends"], cells))
    for part, unit in (("capacity", "kbit/s"), ("loss", "loss probability")):
        sweep = [r for r in rows if r["part"] == part]
        if not sweep:
            continue
        xs = sorted({r["x"] for r in sweep}, key=float)
        codecs = list(dict.fromkeys(r["codec"] for r in sweep))
        by = {(r["codec"], r["x"]): r for r in sweep}
        text.append(f"\n## {part} sweep (received % / final J / t(J<1e-8) in s), x in {unit}\n\n")
        cells = [[x] + [f"{by[c, x]['received_percent']:.1f} / {fmt(by[c, x]['final_cost'])} / "
                        f"{fmt(by[c, x]['time_to_cost_below_1e-8_s'], 'g')}" for c in codecs] for x in xs]
        text.append(markdown_table([unit] + codecs, cells))
    return "".join(text)


def plot_sweep(path: Path, rows: list[dict], part: str, xlabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sweep = [r for r in rows if r["part"] == part]
    fig, (top, mid, bottom) = plt.subplots(3, 1, figsize=(6.5, 8), sharex=True)
    for i, codec in enumerate(dict.fromkeys(r["codec"] for r in sweep)):
        rs = sorted((r for r in sweep if r["codec"] == codec), key=lambda r: float(r["x"]))
        x = [float(r["x"]) for r in rs]
        style = {"marker": "osd^"[i % 4], "ls": ("-", "--", ":", "-.")[i % 4],
                 "label": f"{codec} ({rs[0]['bytes_per_message']} B)"}
        top.plot(x, [r["received_percent"] for r in rs], **style)
        mid.plot(x, [r["time_to_cost_below_1e-8_s"] if r["time_to_cost_below_1e-8_s"] is not None else np.nan
                     for r in rs], **style)
        bottom.semilogy(x, [max(r["final_cost"] or np.nan, 1e-20) for r in rs], **style)
    top.set_ylabel("messages received in %")
    mid.set_ylabel("time to J < 1e-8 in s")
    bottom.set_ylabel("final cost J")
    bottom.set_xlabel(xlabel)
    if part == "capacity":
        bottom.set_xscale("log")
    for ax in (top, mid, bottom):
        ax.grid(alpha=0.3, which="both")
    top.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
