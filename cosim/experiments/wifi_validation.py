"""``dmpc experiment wifi-validation``: the analytic 802.11 model (netem/wifi.py) against ns-3.

For each point of a grid (stations, payload, per-station message rate, PHY rate,
unicast/multicast, background load) the same periodic traffic goes through ns-3's
802.11 model (:class:`netem.ns3_backend.Ns3Channel`) and through the analytic
:class:`netem.wifi.WifiChannel`: every station sends one sample of ``payload`` bytes
every 1/rate s (its own random phase) to every other station. Per point: delivery
ratio and median / p95 latency (send to reception) of both, and whether the
analytic model is within the bars of issue 9: 5 percentage points on delivery,
20 % on median and p95 latency (docs/ns3-backend.md).

The grid varies one factor at a time around a base point (4 stations, 120 B, 40 Hz,
802.11g 54 Mbit/s, unicast, no background), plus a few corners. Writes
``table.csv``, ``table.md``, ``agreement.png`` and ``meta.json`` to OUT
(default ``results/wifi_validation``).
"""

from __future__ import annotations

import argparse
import csv
import json
import random
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

from cosim.experiments.batch import fmt, markdown_table

#: the bars of issue 9: delivery within 5 percentage points, latencies within 20 %
DELIVERY_PP, LATENCY_REL = 5.0, 0.20
#: after the last send both models get this long to deliver (a saturated queue is cut off here in both)
DRAIN_S = 2.0

BASE: dict[str, Any] = {"stations": 4, "payload": 120, "rate_hz": 40.0, "standard": "g", "phy_mbps": 54.0,
                        "multicast": False, "background": 0.0, "mode": "adhoc", "basic_mbps": 6.0}
#: one factor at a time around BASE, then corners
VARIATIONS: list[dict[str, Any]] = (
    [{"stations": n} for n in (2, 3, 5, 6)]
    + [{"payload": p} for p in (20, 60, 200, 320)]
    + [{"rate_hz": r} for r in (10.0, 100.0, 200.0)]
    + [{"phy_mbps": r} for r in (6.0, 12.0, 24.0)]
    + [{"standard": "b", "phy_mbps": 11.0, "basic_mbps": 1.0}, {"standard": "n", "phy_mbps": 65.0}]
    + [{"multicast": True}, {"multicast": True, "stations": 6, "rate_hz": 200.0}]
    + [{"background": b} for b in (0.2, 0.5)]
    + [{"stations": 6, "payload": 320, "rate_hz": 200.0}, {"stations": 6, "payload": 320, "rate_hz": 200.0,
                                                           "phy_mbps": 12.0}]
    + [{"mode": "infrastructure"}, {"mode": "infrastructure", "multicast": True}]
    # the paper_wifi profile's channel (configs/networks/paper_wifi.yaml) with 4 robots + the simulator
    + [{"stations": 5, "standard": "n", "phy_mbps": 65.0, "basic_mbps": 1.0, "mode": "infrastructure",
        "multicast": True, "payload": 320, "rate_hz": 40.0, "background": 0.4}]
)
QUICK = [{}, {"multicast": True}, {"stations": 2, "payload": 20, "rate_hz": 10.0}, {"phy_mbps": 6.0}]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("wifi-validation", help="the analytic 802.11 model against ns-3 (results/wifi_validation)")
    p.add_argument("--quick", action="store_true", help="four points, 1 s each (the test's grid)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per point (default 4, quick 1)")
    p.add_argument("--out", type=Path, default=Path("results") / "wifi_validation")
    p.add_argument("--force", action="store_true", help="replace an earlier result of dmpc at --out")
    p.set_defaults(func=main)


def points(quick: bool) -> list[dict[str, Any]]:
    return [{**BASE, **v} for v in (QUICK if quick else [{}] + VARIATIONS)]


def medium(pt: dict[str, Any]):
    from netem.settings import WifiMedium

    return WifiMedium(standard=pt["standard"], data_rate_mbps=pt["phy_mbps"], basic_rate_mbps=pt["basic_mbps"],
                      multicast=pt["multicast"], mode=pt["mode"], background_stations=4 if pt["background"] else 0,
                      background_load=pt["background"])


def traffic(pt: dict[str, Any], duration: float, seed: int) -> list[tuple[float, int]]:
    """(send time, station) of every sample, in time order: station i every 1/rate from a random phase."""
    rng = random.Random(seed)
    period = 1.0 / pt["rate_hz"]
    out = []
    for i in range(pt["stations"]):
        t = rng.uniform(0.0, period)
        while t < duration:
            out.append((t, i))
            t += period
    return sorted(out)


def _metrics(sent: int, latencies: list[float]) -> dict[str, Optional[float]]:
    lat = np.asarray(latencies)
    return {"delivery": len(lat) / sent if sent else None,
            "median_ms": float(np.median(lat)) * 1e3 if len(lat) else None,
            "p95_ms": float(np.percentile(lat, 95)) * 1e3 if len(lat) else None}


def run_analytic(pt: dict[str, Any], sends: list[tuple[float, int]], ip_bytes: int, seed: int,
                 duration: float) -> dict:
    from netem.wifi import WifiChannel

    names = [f"s{i}" for i in range(pt["stations"])]
    ch = WifiChannel(medium(pt), names, seed)
    lat = []
    for t, i in sends:
        dsts = [d for d in names if d != names[i]]
        lat += [a - t for a in ch.transmit(t, names[i], ip_bytes, dsts, pt["multicast"])
                if a is not None and a <= duration + DRAIN_S]
    return _metrics(len(sends) * (pt["stations"] - 1), lat)


def run_ns3(pt: dict[str, Any], sends: list[tuple[float, int]], ip_bytes: int, seed: int, duration: float) -> dict:
    from netem.ns3_backend import WARMUP_S, Ns3Channel
    from netem.settings import Ns3Settings

    names = [f"s{i}" for i in range(pt["stations"])]
    geometry = Ns3Settings()
    # the stations 1 m apart on a line: well inside radio range, no hidden terminals
    ch = Ns3Channel(medium(pt), names, seed, None, geometry, {n: (float(i), 0.0) for i, n in enumerate(names)})
    try:
        ch.ch.stopOnRx = False
        for ident, (t, i) in enumerate(sends):
            if pt["multicast"]:
                ch.transmit_at(t, names[i], ip_bytes, None, ident)
            else:
                for d in names:
                    if d != names[i]:
                        ch.transmit_at(t, names[i], ip_bytes, d, ident)
        ch.ch.RunUntil(WARMUP_S + duration + DRAIN_S)
        # a station hears its own multicast back from the AP (infrastructure): not a delivery
        lat = [a.t - WARMUP_S - sends[a.id][0] for a in ch.ch.arrivals if a.dst != sends[a.id][1]]
    finally:
        ch.close()
    return _metrics(len(sends) * (pt["stations"] - 1), lat)


def compare(pt: dict[str, Any], duration: float, seed: int = 1) -> dict[str, Any]:
    """One grid point through both models: their metrics and whether the analytic one meets the bars."""
    from netem.links import wire_bytes

    sends = traffic(pt, duration, seed)
    ip_bytes = wire_bytes(pt["payload"], True, 0)
    a = run_analytic(pt, sends, ip_bytes, seed, duration)
    n = run_ns3(pt, sends, ip_bytes, seed, duration)
    row = {**pt, "ip_bytes": ip_bytes, "samples": len(sends)}
    for key in ("delivery", "median_ms", "p95_ms"):
        row[f"ns3_{key}"], row[f"model_{key}"] = n[key], a[key]
    row["delivery_ok"] = (n["delivery"] is not None and a["delivery"] is not None
                          and abs(n["delivery"] - a["delivery"]) * 100.0 <= DELIVERY_PP)
    for key in ("median_ms", "p95_ms"):
        row[f"{key}_ok"] = (n[key] is not None and a[key] is not None
                            and abs(a[key] - n[key]) <= LATENCY_REL * n[key])
    row["ok"] = row["delivery_ok"] and row["median_ms_ok"] and row["p95_ms_ok"]
    return row


def range_sweep(rate_mbps: float, multicast: bool, bins_m: float = 10.0) -> dict[float, float]:
    """Delivered fraction by distance in ns-3 (default geometry): station b drives from 5 m to 255 m away
    from station a at 10 m/s while a sends 200-B datagrams at 100 Hz (802.11g)."""
    from netem.ns3_backend import WARMUP_S, Ns3Channel
    from netem.settings import Ns3Settings, WifiMedium

    w = WifiMedium(standard="g", data_rate_mbps=rate_mbps, basic_rate_mbps=6.0, multicast=multicast)
    ch = Ns3Channel(w, ["a", "b"], 1, None, Ns3Settings(), {"a": (0.0, 0.0), "b": (5.0, 0.0)})
    dist = []
    try:
        ch.ch.stopOnRx = False
        for step in range(250):
            d, t = 5.0 + step, 0.1 * step
            ch.move(t, "b", d, 0.0)
            for j in range(10):
                ch.transmit_at(t + 0.005 + 0.009 * j, "a", 200, None if multicast else "b", len(dist))
                dist.append(d)
        ch.ch.RunUntil(WARMUP_S + 26.0)
        got = {a.id for a in ch.ch.arrivals}
    finally:
        ch.close()
    sums: dict[float, list[int]] = {}
    for i, d in enumerate(dist):
        s = sums.setdefault(bins_m * (d // bins_m), [0, 0])
        s[0] += 1
        s[1] += i in got
    return {b: n_got / n for b, (n, n_got) in sorted(sums.items())}


def range_report(sweeps: dict[str, dict[float, float]]) -> str:
    bins = sorted(next(iter(sweeps.values())))
    header = ["distance m"] + list(sweeps)
    body = [[f"{b:g}-{b + 10:g}"] + [fmt(sw[b], ".2f") for sw in sweeps.values()] for b in bins if b <= 100]
    return ("# Radio range of the ns-3 backend's default geometry\n\nDelivered fraction by distance (log-distance "
            "path loss, exponent 3, 46.68 dB at 1 m, 16.02 dBm; docs/ns3-backend.md); beyond 100 m nothing "
            "arrives.\n\n" + markdown_table(header, body))


def _label(r: dict[str, Any]) -> str:
    return (f"{r['stations']} st, {r['payload']} B, {r['rate_hz']:g} Hz, 802.11{r['standard']} {r['phy_mbps']:g}"
            f"/{r['basic_mbps']:g}, {'multi' if r['multicast'] else 'uni'}, bg {r['background']:g}"
            f"{', infra' if r['mode'] == 'infrastructure' else ''}")


def report(rows: list[dict[str, Any]], duration: float) -> str:
    ok = sum(r["ok"] for r in rows)
    head = (f"# The analytic 802.11 model against ns-3 3.44\n\n{ok} of {len(rows)} points meet the bars "
            f"(delivery within {DELIVERY_PP:g} pp, median and p95 latency within {LATENCY_REL:.0%}); "
            f"{duration:g} s of traffic per point, every station to every other. `dmpc experiment "
            "wifi-validation` (cosim/experiments/wifi_validation.py).\n\n")
    header = ["point", "ns-3 delivered", "model delivered", "ns-3 median ms", "model median ms", "ns-3 p95 ms",
              "model p95 ms", "meets bars"]
    body = [[_label(r), fmt(r["ns3_delivery"], ".3f"), fmt(r["model_delivery"], ".3f"),
             fmt(r["ns3_median_ms"], ".3f"), fmt(r["model_median_ms"], ".3f"), fmt(r["ns3_p95_ms"], ".3f"),
             fmt(r["model_p95_ms"], ".3f"),
             "yes" if r["ok"] else "no: " + ", ".join(k for k in ("delivery", "median_ms", "p95_ms")
                                                      if not r[f"{k}_ok"])] for r in rows]
    return head + markdown_table(header, body)


def plot(path: Path, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, key, unit in zip(axes, ("delivery", "median_ms", "p95_ms"), ("ratio", "ms", "ms")):
        pairs = [(r[f"ns3_{key}"], r[f"model_{key}"], r["ok"]) for r in rows
                 if r[f"ns3_{key}"] is not None and r[f"model_{key}"] is not None]
        x = np.array([p[0] for p in pairs])
        y = np.array([p[1] for p in pairs])
        ok = np.array([p[2] for p in pairs], bool)
        hi = max(float(x.max(initial=0)), float(y.max(initial=0))) * 1.1 or 1.0
        lo = 0.0 if key == "delivery" else min(float(x.min(initial=hi)), float(y.min(initial=hi))) / 1.5
        line = np.linspace(lo, hi, 50) if key == "delivery" else np.geomspace(lo, hi, 50)
        if key != "delivery":  # sub-millisecond and saturated points on one plot
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.plot(line, line, "k-", lw=0.8, label="y = x")
        if key == "delivery":
            ax.fill_between(line, line - DELIVERY_PP / 100, line + DELIVERY_PP / 100, color="g", alpha=0.15,
                            label=f"±{DELIVERY_PP:g} pp")
        else:
            ax.fill_between(line, line * (1 - LATENCY_REL), line * (1 + LATENCY_REL), color="g", alpha=0.15,
                            label=f"±{LATENCY_REL:.0%}")
        ax.scatter(x[ok], y[ok], s=18, c="tab:blue", label="point meets all bars")
        ax.scatter(x[~ok], y[~ok], s=22, c="tab:red", marker="x", label="point misses a bar")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel(f"ns-3 {key} ({unit})")
        ax.set_ylabel(f"analytic model {key} ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("analytic 802.11 model (netem/wifi.py) against ns-3 3.44")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from cosim.outputs import atomic_directory, check_directory
    from netem.ns3_backend import load

    duration = args.duration if args.duration is not None else (1.0 if args.quick else 4.0)
    check_directory(args.out, args.force)
    load()  # a missing ns3 package is a ConfigError before any work
    grid = points(args.quick)
    t0 = time.perf_counter()
    rows = []
    with Progress() as progress:
        task = progress.add_task("wifi validation points", total=len(grid))
        for pt in grid:
            rows.append(compare(pt, duration))
            progress.advance(task)
    with atomic_directory(args.out, args.force) as tmp:
        with open(tmp / "table.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        (tmp / "table.md").write_text(report(rows, duration))
        if not args.quick:
            sweeps = {"6 Mbit/s broadcast": range_sweep(6.0, True), "54 Mbit/s unicast": range_sweep(54.0, False)}
            (tmp / "range.md").write_text(range_report(sweeps))
        plot(tmp / "agreement.png", rows)
        meta = {"points": len(rows), "duration_s": duration, "quick": args.quick,
                "wall_time_s": time.perf_counter() - t0}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    print((args.out / "table.md").read_text())
    return 0
