"""Wall time of the ns-3 backend on the paper's 4-robot run, beside the analytic backend's on the same run.

The run: parallel parking, four robots, p̄ = 10, T = 200 s, full communication (FC), not
waiting (paper tables 3 and 4), on one 802.11g profile (ad hoc, unicast per reader at
54 Mbit/s, the candidates on the air). The ns-3 time includes compiling the channel
(cppyy, once per process); it is printed apart. CPU time is printed beside the wall time: on a shared
machine the wall time is the load's. Bar: ≤ 60 s for the ns-3 run (issue 9).

    .venv/bin/python benchmarks/bench_ns3.py [--duration 200] [--background 0.0]
"""

from __future__ import annotations

import argparse
import time

from cosim.config import validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.summary import summarise
from netem.ns3_backend import load
from tests.conftest import scenario_doc

BAR_S = 60.0


def profile(backend: str, background: float) -> dict:
    return {"name": f"bench_wifi_{backend}", "backend": backend, "topics": ["candidate"],
            "shared_medium": {"model": "wifi", "standard": "g", "data_rate_mbps": 54.0,
                              "background_stations": 2 if background else 0, "background_load": background}}


def run(backend: str, duration: float, background: float) -> tuple[float, float, dict]:
    doc = scenario_doc("parallel_parking_4", duration_s=duration, policy={"name": "no-wait"},
                       controller={"horizon": 20, "dt": 0.25, "iterations": 10},
                       network=profile(backend, background))
    s = validate_scenario(doc)
    t0, c0 = time.perf_counter(), time.process_time()
    rec = run_inproc(s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sm = summarise(rec)
    return wall, cpu, sm if isinstance(sm, dict) else sm.__dict__


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--background", type=float, default=0.0, help="background airtime share (2 stations)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    load()
    compile_s = time.perf_counter() - t0
    rows = []
    for backend in ("analytic", "ns3"):
        wall, cpu, sm = run(backend, args.duration, args.background)
        rows.append((backend, wall, sm))
        print(f"{backend:>8}: wall {wall:7.1f} s  cpu {cpu:7.1f} s  received {sm['received_fraction']:.3f}  "
              f"final cost {sm['final_cost']:.3e}  error {sm['error']}", flush=True)
    ns3_wall = rows[1][1]
    print(f"ns-3 channel compile (once per process): {compile_s:.1f} s")
    print(f"ns-3 backend, 4 robots, p̄=10, T={args.duration:g} s, FC no-wait: {ns3_wall:.1f} s wall "
          f"(bar {BAR_S:g} s: {'met' if ns3_wall <= BAR_S else 'MISSED'}); analytic: {rows[0][1]:.1f} s")
    return 0 if ns3_wall <= BAR_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
