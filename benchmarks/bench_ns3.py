"""Wall time of the ns-3 backend on the paper's 4-robot run, beside the analytic backend's on the same run.

The run: parallel parking, four robots, p̄ = 10, T = 200 s, full communication (FC), not
waiting (paper tables 3 and 4), on one 802.11g profile (ad hoc, unicast per reader at
54 Mbit/s, the candidates on the air). The ns-3 time includes compiling the channel
(cppyy, once per process); it is printed apart. CPU time is printed beside the wall time: on a shared
machine the wall time is the load's. Bar: ≤ 60 s for the ns-3 run (issue 9). The ns-3 run includes the
controller's own time, which is what the analytic run takes: their difference is printed as ns-3's part.

``--paper-profile`` times the paper-table row itself instead: ``dmpc experiment embedded``'s
"FC (not waiting)" at p̄ = 10 on its ``paper_wifi`` profile (802.11n, multicast via the AP,
40 % of the airtime to background stations, whose frames ns-3 simulates one by one).

    .venv/bin/python benchmarks/bench_ns3.py [--duration 200] [--background 0.0] [--paper-profile]
"""

from __future__ import annotations

import argparse
import time

from cosim.config import read_yaml, scenario_file, validate_scenario
from cosim.engines.inproc import run_inproc
from cosim.summary import summarise
from netem.ns3_backend import load

BAR_S = 60.0


def profile(backend: str, background: float) -> dict:
    return {"name": f"bench_wifi_{backend}", "backend": backend, "topics": ["candidate"],
            "shared_medium": {"model": "wifi", "standard": "g", "data_rate_mbps": 54.0,
                              "background_stations": 2 if background else 0, "background_load": background}}


def scenario(backend: str, duration: float, background: float, paper: bool) -> dict:
    if paper:
        from cosim.experiments import embedded

        base = read_yaml(scenario_file(embedded.SCENARIO), "scenario file")
        return dict(embedded.jobs(backend, base, duration, []))["10|FC (not waiting)"]
    return {**read_yaml(scenario_file("parallel_parking_4"), "scenario file"), "duration_s": duration,
            "policy": {"name": "no-wait"}, "controller": {"horizon": 20, "dt": 0.25, "iterations": 10},
            "network": profile(backend, background)}


def run(backend: str, duration: float, background: float, paper: bool) -> tuple[float, float, dict]:
    s = validate_scenario(scenario(backend, duration, background, paper))
    t0, c0 = time.perf_counter(), time.process_time()
    rec = run_inproc(s)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sm = summarise(rec)
    return wall, cpu, sm if isinstance(sm, dict) else sm.__dict__


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--background", type=float, default=0.0, help="background airtime share (2 stations)")
    ap.add_argument("--paper-profile", action="store_true", help="the paper-table row on its paper_wifi profile")
    args = ap.parse_args()
    t0 = time.perf_counter()
    load()
    compile_s = time.perf_counter() - t0
    times = {}
    for backend in ("analytic", "ns3"):
        wall, cpu, sm = run(backend, args.duration, args.background, args.paper_profile)
        times[backend] = (wall, cpu)
        print(f"{backend:>8}: wall {wall:7.1f} s  cpu {cpu:7.1f} s  received {sm['received_fraction']:.3f}  "
              f"final cost {sm['final_cost']:.3e}  error {sm['error']}", flush=True)
    (a_wall, a_cpu), (n_wall, n_cpu) = times["analytic"], times["ns3"]
    frames = sm["network"]["medium"]["frames"]
    print(f"ns-3 channel compile (once per process): {compile_s:.1f} s")
    print(f"ns-3's part (ns-3 run - analytic run): wall {n_wall - a_wall:.1f} s  cpu {n_cpu - a_cpu:.1f} s  "
          f"({frames} foreground frames, {(n_cpu - a_cpu) / max(frames, 1) * 1e6:.0f} us of cpu per one); "
          f"ns-3 / analytic: wall {n_wall / a_wall:.2f}  cpu {n_cpu / a_cpu:.2f}")
    where = "paper_wifi" if args.paper_profile else "802.11g unicast"
    print(f"ns-3 backend, 4 robots, p̄=10, T={args.duration:g} s, FC no-wait, {where}: {n_wall:.1f} s wall, "
          f"{n_cpu:.1f} s cpu "
          f"(bar {BAR_S:g} s: {'met' if n_wall <= BAR_S else 'MISSED'}); analytic: {a_wall:.1f} s wall, "
          f"{a_cpu:.1f} s cpu")
    return 0 if n_wall <= BAR_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
