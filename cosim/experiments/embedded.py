"""``dmpc experiment embedded``: the paper's tables 3 and 4 (section 5.3) over one physical Wi-Fi profile.

Four robots parallel parking (``parallel_parking_4``), T = 200 s, p̄ = 3 and 10,
full communication (FC) and the autoencoder (RC), waiting and not waiting: eight
rows per backend, every one over the ``paper_wifi`` profile (an 802.11n channel
built from physical parameters, docs/channel-model.md), with the paper's numbers
beside each row. The simulator paces as the paper's did (``realtime-wait``: at
least δt per step, never before every robot's input), so a run's runtime is T
unless waiting overran δt.

Backends are scenario overrides (``--set`` strings), so adding one is one entry
of :data:`BACKENDS`:

- ``analytic``: the inproc engine on virtual time, the analytic channel;
- ``dds``: real processes on the wall clock, the channel in the medium relay;
- ``ns3``: the inproc engine through ns-3's Wi-Fi model (``network.backend: ns3``,
  available once that backend is in the schema).

Writes ``table.csv``, ``table.md`` and ``meta.json`` to OUT (default
``results/embedded``); ``--quick`` runs T = 1 s (a smoke test of the whole path,
not the paper's numbers).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple, Optional

import yaml

from cosim.config import ConfigError, apply_overrides, network_mapping, scenario_file, validate_scenario
from cosim.experiments.batch import fmt, markdown_table, run_batch

SCENARIO = "parallel_parking_4"
PROFILE = "paper_wifi"
QUICK_DURATION_S = 1.0
#: a run stops when its clock reaches this many T (scenario ``max_runtime_s``): the paper's longest row took
#: 2.3 T, and a waiting run over a saturated channel may crawl for hours; such a row's runtime reads "≥ 5 T"
RUNTIME_LIMIT_T = 5.0

#: backend -> the scenario overrides that select it (applied after the case's own)
BACKENDS: dict[str, list[str]] = {
    "analytic": ["engine=inproc"],
    "dds": ["engine=dds"],
    "ns3": ["engine=inproc", "network.backend=ns3"],
}
#: codec cases as the paper names them
CODECS = {"FC": {"name": "identity"}, "RC": {"name": "autoencoder"}}
POLICIES = {"not waiting": "no-wait", "waiting": "wait"}
#: the paper's tables 3 (p̄ = 3, five runs) and 4 (p̄ = 10, two runs): (received %, runtime in s)
PAPER = {
    (3, "FC (not waiting)"): (98.67, 199.87), (3, "FC (waiting)"): (99.63, 202.78),
    (3, "RC (not waiting)"): (98.64, 199.83), (3, "RC (waiting)"): (99.78, 201.48),
    (10, "FC (not waiting)"): (0.0, 200.03), (10, "FC (waiting)"): (99.65, 453.07),
    (10, "RC (not waiting)"): (96.67, 199.91), (10, "RC (waiting)"): (98.33, 205.82),
}
COLUMNS = ["backend", "type", "p", "received_pct", "runtime_s", "paper_received_pct", "paper_runtime_s",
           "complete", "runtime_limited", "bytes_per_message", "deadline_misses", "resends", "airtime_share",
           "final_cost", "error"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("embedded", help="paper tables 3 and 4 over the physical Wi-Fi profile (results/embedded)")
    p.add_argument("--quick", action="store_true", help=f"T = {QUICK_DURATION_S:g} s instead of 200 s (smoke test)")
    p.add_argument("--duration", type=float, default=None, help="override T (s); the shape criteria scale with it")
    p.add_argument("--backend", default="analytic", help=f"comma-separated subset of {','.join(BACKENDS)}")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario override for every run (repeatable)")
    p.add_argument("--out", type=Path, default=Path("results") / "embedded")
    p.add_argument("--workers", type=int, default=2, help="parallel inproc runs")
    p.add_argument("--force", action="store_true", help="replace an earlier result of dmpc at --out")
    p.set_defaults(func=main)


def cases(base: dict, duration: float) -> list[tuple[str, dict]]:
    """(label 'p̄|type', raw scenario) for the eight rows of tables 3 and 4."""
    out, network = [], network_mapping(PROFILE)
    for iters in (3, 10):
        for codec, codec_doc in CODECS.items():
            for wait, policy in POLICIES.items():
                doc = {**base, "duration_s": duration, "max_runtime_s": RUNTIME_LIMIT_T * duration,
                       "pacing": "realtime-wait", "network": network,
                       "codec": codec_doc, "policy": {"name": policy},
                       "controller": {**base.get("controller", {}), "iterations": iters}}
                out.append((f"{iters}|{codec} ({wait})", doc))
    return out


def backends_of(arg: str) -> list[str]:
    names = [b.strip() for b in arg.split(",") if b.strip()]
    unknown = [b for b in names if b not in BACKENDS]
    if not names or unknown:
        raise ConfigError(f"--backend: expected a subset of {','.join(BACKENDS)}, got {arg!r}")
    return names


def jobs(backend: str, base: dict, duration: float, overrides: list[str]) -> list[tuple[str, dict]]:
    """The eight cases with the backend's and the user's overrides applied (validated here, before any run)."""
    out = []
    for label, doc in cases(base, duration):
        doc = apply_overrides(doc, BACKENDS[backend] + overrides)
        validate_scenario(doc)
        out.append((label, doc))
    return out


def run_backend(backend: str, todo: list[tuple[str, dict]], workers: int) -> list[dict]:
    """Rows of one backend: inproc runs in parallel (run_batch), dds runs one after another."""
    if backend != "dds":
        return [row(backend, r.label, r.summary) for r in run_batch(todo, workers, f"embedded ({backend})")]
    import shutil

    from cosim.engines.dds import run_dds

    rows = []
    for label, doc in todo:
        rec = run_dds(validate_scenario(doc))
        if rec.scratch is not None:
            shutil.rmtree(rec.scratch, ignore_errors=True)
        rows.append(row(backend, label, rec.summary()))
    return rows


def row(backend: str, label: str, sm: dict[str, Any]) -> dict[str, Any]:
    iters, kind = label.split("|")
    runtime = sm["emulated_runtime_s"] if sm["emulated_runtime_s"] is not None else sm["wall_time_s"]
    paper = PAPER[(int(iters), kind)]
    medium = (sm.get("network") or {}).get("medium") or {}
    share = medium["airtime_s"] / medium["span_s"] if medium.get("span_s") else None  # while it ran
    return {
        "backend": backend, "type": kind, "p": int(iters),
        "received_pct": round(100.0 * (sm["received_fraction"] or 0.0), 2), "runtime_s": round(runtime, 2),
        "paper_received_pct": paper[0], "paper_runtime_s": paper[1],
        "complete": sm["complete"], "bytes_per_message": sm["payload_bytes_per_message"],
        "deadline_misses": sum(a["deadline_misses"] for a in sm["agents"]),
        "resends": sum(a["resends"] for a in sm["agents"]),
        "airtime_share": None if share is None else round(share, 3),
        "final_cost": sm["final_cost"], "error": sm["error"] or "",
        "runtime_limited": "RuntimeLimit" in (sm["error"] or ""),  # runtime_s is a lower bound
    }


class Criterion(NamedTuple):
    """One cell of the expected shape: row (p̄, kind), its column ``key``, and the test of its value."""

    p: int
    kind: str
    key: str
    text: str
    test: Callable[[float], bool]
    #: a run stopped at the runtime limit still holds it (its runtime is a lower bound: "runtime ≥ x")
    holds_at_limit: bool = False


def shape(rows: list[dict], duration: float) -> list[tuple[str, str, bool]]:
    """Issue 9's expected shape, per backend: (backend, criterion, holds)."""
    T = duration
    criteria = [Criterion(3, kind, "received_pct", "received ≥ 97 %", lambda v: v >= 97.0)
                for kind in ("FC (not waiting)", "FC (waiting)", "RC (not waiting)", "RC (waiting)")]
    criteria += [Criterion(3, kind, "runtime_s", "runtime ≤ 1.05 T", lambda v: v <= 1.05 * T)
                 for kind in ("FC (waiting)", "RC (waiting)")]
    criteria += [Criterion(10, "FC (not waiting)", "received_pct", "received ≤ 5 %", lambda v: v <= 5.0),
                 Criterion(10, "FC (waiting)", "runtime_s", "runtime ≥ 1.8 T", lambda v: v >= 1.8 * T, True),
                 Criterion(10, "RC (not waiting)", "received_pct", "received ≥ 90 %", lambda v: v >= 90.0),
                 Criterion(10, "RC (waiting)", "runtime_s", "runtime ≤ 1.15 T", lambda v: v <= 1.15 * T)]
    out = []
    for backend in dict.fromkeys(r["backend"] for r in rows):
        by = {(r["p"], r["type"]): r for r in rows if r["backend"] == backend}
        for c in criteria:
            r = by.get((c.p, c.kind))
            # a run that failed holds no criterion (its runtime and counts stop where it gave up), except a
            # lower bound on the runtime of one stopped at the runtime limit
            counts = r is not None and (r["complete"] or (r["runtime_limited"] and c.holds_at_limit))
            out.append((backend, f"p̄={c.p} {c.kind}: {c.text}", counts and c.test(r[c.key])))
    return out


def report(rows: list[dict], duration: float) -> str:
    head = (f"## Paper tables 3 and 4 over the `{PROFILE}` profile\n\n"
            f"Four robots parallel parking, T = {duration:g} s, simulator pacing `realtime-wait` (the paper's: "
            "never before every input). `runtime` is the emulated time (inproc) or the simulator's wall time "
            f"(dds); a run stops at {RUNTIME_LIMIT_T:g} T (\"≥\": stopped there). Paper: Schiz & Ebel, section 5.3, "
            "tables 3 (p̄ = 3) and 4 (p̄ = 10).\n\n")
    cells = [[r["backend"], r["type"], r["p"], r["bytes_per_message"], f"{r['received_pct']:.2f}",
              f"{r['paper_received_pct']:.2f}", ("≥ " if r["runtime_limited"] else "") + f"{r['runtime_s']:.2f}",
              f"{r['paper_runtime_s']:.2f}",
              fmt(r["airtime_share"], ".2f"), r["deadline_misses"], r["resends"], fmt(r["final_cost"]),
              "yes" if r["complete"] else f"no: {r['error'][:90]}"] for r in rows]
    table = markdown_table(["backend", "type", "p̄", "bytes/msg", "received %", "paper %", "runtime, s",
                            "paper runtime, s", "channel busy", "deadline misses", "re-sends", "final J",
                            "complete"], cells)
    checks = shape(rows, duration)
    lines = "".join(f"- {'holds' if ok else '**does not hold**'}: {backend}, {text}\n"
                    for backend, text, ok in checks)
    why = ("\nWhy the rows come out as they do (airtime per candidate, the waiting robots' re-sends against the "
           "channel's capacity): docs/channel-model.md, section \"The paper's tables 3 and 4\". `channel busy` is "
           "the share of the channel the run's frames took while it was in use (1.00: saturated, queues grow).\n")
    return head + table + "\n### Expected shape (issue 9)\n\n" + lines + why


def rows_of(path: Path) -> list[dict]:
    """The rows of a table.csv, typed as :func:`row` makes them (to re-render table.md)."""
    out = []
    for r in csv.DictReader(path.open()):
        out.append({**r, "p": int(r["p"]), "complete": r["complete"] == "True",
                    "runtime_limited": r.get("runtime_limited") == "True",
                    **{k: float(r[k]) for k in ("received_pct", "runtime_s", "paper_received_pct",
                                                "paper_runtime_s")},
                    **{k: int(r[k]) for k in ("bytes_per_message", "deadline_misses", "resends")},
                    **{k: float(r[k]) if r[k] else None for k in ("airtime_share", "final_cost")}})
    return out


def main(args: argparse.Namespace) -> int:
    from cosim.outputs import atomic_directory, check_directory

    backends = backends_of(args.backend)
    base = yaml.safe_load(scenario_file(SCENARIO).read_text())
    duration = QUICK_DURATION_S if args.quick else float(args.duration or base["duration_s"])
    todo = {b: jobs(b, base, duration, args.overrides) for b in backends}  # every config checked up front
    check_directory(args.out, args.force)
    t0 = time.perf_counter()
    rows = [r for b in backends for r in run_backend(b, todo[b], args.workers)]
    with atomic_directory(args.out, args.force) as tmp:
        with (tmp / "table.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows(rows)
        (tmp / "table.md").write_text(report(rows, duration))
        meta = {"scenario": SCENARIO, "profile": PROFILE, "backends": backends, "overrides": args.overrides,
                "duration_s": duration, "quick": args.quick, "wall_time_s": time.perf_counter() - t0}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    print((args.out / "table.md").read_text())
    return 0
