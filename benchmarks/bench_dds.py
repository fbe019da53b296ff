"""The DDS engine's speed: lock-step real-time factor, start-up, candidate rounds, netem overhead.

1. Lock-step real-time factor (simulated time / wall time of the simulator's
   stepping) for N = 2, 4, 6 robots, p̄ = 3, on the ``dds`` engine (N agents +
   simulator + recorder as processes, real DDS on loopback, ideal netem profile),
   beside the ``inproc`` engine on the same scenario in the same run (baseline).
   N = 2 is the paper example, N = 4 and 6 are random tasks (offsets on a 1 m circle).
   Both engines must give the same trajectory (checked). Bar: N = 4 ≥ 20x real time.
2. Start-up: launch of the processes -> every process READY. Bar: ≤ 5 s.
3. Candidate round: per agent and iteration, publish -> every peer's candidate in
   (from the agents' own statistics in the runs above); and a two-process
   ping-pong round trip through the transport beside raw cyclonedds (baseline).
4. The medium relay: the same ping-pong with both directions through a relay
   process (what every sample of an emulated network goes through), beside the
   direct transport: the relay hop's cost per round trip.

    .venv/bin/python benchmarks/bench_dds.py [--duration 50] [--rounds 2000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from cosim.config import validate_scenario
from cosim.engines.dds import run_dds
from cosim.engines.inproc import run_inproc
from cosim.resources import shipped
from cosim.tasks import random_task
from netem.ddsconfig import DomainLease

RTF_BAR, READY_BAR_S = 20.0, 5.0


def scenario(n: int, duration: float, engine: str):
    import yaml

    if n == 2:
        doc = yaml.safe_load(shipped("scenario", "paper_example_n2", "scenario").read_text())
        doc["duration_s"] = duration
    else:
        doc = random_task(1, n, extent=5.0, duration_s=duration)
    doc.update(engine=engine, plant={"model": "exact_unicycle"}, network="ideal")
    return validate_scenario(doc)


ECHO = textwrap.dedent("""
    import sys, time
    mode, domain, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    if mode == "raw":
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        from netem.ddsconfig import DdsNetwork
        from netem.dds_types import DATA_QOS, Candidate
        dom = Domain(domain, DdsNetwork.loopback().xml()); dp = DomainParticipant(domain)
        t_ping, t_pong = Topic(dp, "ping", Candidate), Topic(dp, "pong", Candidate)
        r, w = DataReader(dp, t_ping, DATA_QOS), DataWriter(dp, t_pong, DATA_QOS)
        ws = WaitSet(dp); ws.attach(ReadCondition(r, SampleState.Any | ViewState.Any | InstanceState.Any))
        done = 0
        while done < rounds:
            ws.wait(int(5e9))
            for m in r.take(16):
                if m.sample_info.valid_data:
                    w.write(Candidate(sender=1, k=m.k, p=0, codec=m.codec, model=m.model, code=m.code)); done += 1
        time.sleep(0.5)
    else:
        from netem.dds import AgentTransport
        from netem.topology import Roster
        from netem.messages import Candidate
        tr = AgentTransport(1, Roster(2, 0), domain_id=domain, run_id="pp", relayed=mode == "relayed")
        done = 0
        while done < rounds:
            for m in tr.receive("candidate", 5.0):
                tr.send("candidate", Candidate(sender=1, k=m.k, p=0, codec=m.codec, model=m.model, code=m.code)); done += 1
        tr.flush(2.0); tr.sleep(0.5); tr.close()
""")


RELAY = textwrap.dedent("""
    import sys
    from netem.relay import MediumRelay
    from netem.settings import NetworkProfile
    from netem.topology import Roster
    relay = MediumRelay(Roster(2, 0), NetworkProfile(name="zero"), 0, 0.25, domain_id=int(sys.argv[1]), run_id="pp")
    try:
        relay.serve(600.0)
    finally:
        relay.close()
""")


def ping_pong(mode: str, domain: int, rounds: int) -> np.ndarray:
    """Round-trip times (s) of ``rounds`` candidates to an echo process and back."""

    echo = subprocess.Popen([sys.executable, "-c", ECHO, mode, str(domain), str(rounds + 100)])
    relay = subprocess.Popen([sys.executable, "-c", RELAY, str(domain)]) if mode == "relayed" else None
    code = bytes(320)
    rtt = []
    try:
        if mode == "raw":
            from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
            from cyclonedds.domain import Domain, DomainParticipant
            from cyclonedds.pub import DataWriter
            from cyclonedds.sub import DataReader
            from cyclonedds.topic import Topic

            from netem.dds_types import DATA_QOS, Candidate
            from netem.ddsconfig import DdsNetwork

            dom = Domain(domain, DdsNetwork.loopback().xml())
            dp = DomainParticipant(domain)
            w = DataWriter(dp, Topic(dp, "ping", Candidate), DATA_QOS)
            r = DataReader(dp, Topic(dp, "pong", Candidate), DATA_QOS)
            ws = WaitSet(dp)
            ws.attach(ReadCondition(r, SampleState.Any | ViewState.Any | InstanceState.Any))
            while w.get_publication_matched_status().current_count < 1 or \
                    r.get_subscription_matched_status().current_count < 1:
                time.sleep(0.01)
            for k in range(rounds + 100):
                t = time.perf_counter()
                w.write(Candidate(sender=0, k=k, p=0, codec=1, model=0, code=code))
                got = False
                while not got:
                    ws.wait(int(5e9))
                    got = any(m.sample_info.valid_data and m.k == k for m in r.take(16))
                rtt.append(time.perf_counter() - t)
            del w, r, ws, dp, dom
        else:
            from netem.dds import AgentTransport
            from netem.messages import Candidate
            from netem.topology import Roster

            tr = AgentTransport(0, Roster(2, 0), domain_id=domain, run_id="pp", relayed=mode == "relayed")
            while tr.data_writer("candidate").get_publication_matched_status().current_count < 1 or \
                    tr.inputs["candidate"].reader.get_subscription_matched_status().current_count < 1:
                time.sleep(0.01)
            for k in range(rounds + 100):
                t = time.perf_counter()
                tr.send("candidate", Candidate(sender=0, k=k, p=0, codec=1, model=0, code=code))
                got = False
                while not got:
                    got = any(m.k == k for m in tr.receive("candidate", 5.0))
                rtt.append(time.perf_counter() - t)
            tr.close()
    finally:
        echo.wait(30)
        if relay is not None:
            relay.terminate()
            relay.wait(30)
    return np.array(rtt[100:])  # the first 100 warm up


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=50.0, help="simulated seconds per run")
    ap.add_argument("--rounds", type=int, default=2000, help="ping-pong round trips per variant")
    ap.add_argument("--plot", type=Path, default=Path(__file__).resolve().parents[1] / "results" / "bench_dds.png")
    args = ap.parse_args()
    ok = True

    print(f"1-3. lock-step runs, p̄ = 3, {args.duration:g} s simulated, ideal network")
    print(f"  {'N':>2} {'inproc x':>9} {'dds x':>7} {'ready s':>8} {'round ms p50/p95':>17} {'same traj':>9}")
    rows = []
    for n in (2, 4, 6):
        ref = run_inproc(scenario(n, args.duration, "inproc"))
        rec = run_dds(scenario(n, args.duration, "dds"))
        sm, rs = rec.summary(), ref.summary()
        if not rec.complete:
            print(f"  N={n}: dds run failed: {rec.error}")
            ok = False
            continue
        same = float(np.nanmax(np.abs(rec.poses - ref.poses))) <= 1e-12
        p50 = np.mean([a["round_ms_p50"] for a in sm["agents"]])
        p95 = np.mean([a["round_ms_p95"] for a in sm["agents"]])
        ready = sm["dds"]["launch_to_ready_s"]
        rows.append((n, rs["real_time_factor"], sm["real_time_factor"], ready, p50, p95, same))
        print(f"  {n:>2} {rs['real_time_factor']:>9.1f} {sm['real_time_factor']:>7.1f} {ready:>8.2f} "
              f"{p50:>8.2f}/{p95:<8.2f} {str(same):>9}")
        ok &= same
    for n, _, rtf, ready, *_ in rows:
        if n == 4:
            ok &= rtf >= RTF_BAR
            print(f"  bar: N = 4 lock-step ≥ {RTF_BAR:g}x real time: {rtf:.1f}x {verdict(rtf >= RTF_BAR)}")
    worst_ready = max(r[3] for r in rows) if rows else float("inf")
    ok &= worst_ready <= READY_BAR_S
    print(f"  bar: all processes ready ≤ {READY_BAR_S:g} s after launch: worst {worst_ready:.2f} s "
          f"{verdict(worst_ready <= READY_BAR_S)}")

    print(f"\n3-4. two-process ping-pong, {args.rounds} round trips of one candidate (40 float64)")
    res = {}
    for mode in ("raw", "transport", "relayed"):
        with DomainLease() as lease:
            res[mode] = ping_pong(mode, lease.domain_id, args.rounds)
    for mode, label in (("raw", "raw cyclonedds (generic CDR) [baseline]"), ("transport", "our transport, direct"),
                        ("relayed", "our transport through the medium relay")):
        rtt = res[mode]
        print(f"  {label:42s} round trip median {np.median(rtt) * 1e6:7.1f} µs, "
              f"p95 {np.percentile(rtt, 95) * 1e6:7.1f} µs")
    hop = (np.median(res["relayed"]) - np.median(res["transport"])) * 1e6 / 2
    print(f"  the relay hop adds {hop:.1f} µs per message (median, half a round trip)")

    if rows:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ns = [r[0] for r in rows]
        ax.plot(ns, [r[1] for r in rows], "o-", label="inproc (one process)")
        ax.plot(ns, [r[2] for r in rows], "s-", label="dds (N+2 processes)")
        ax.axhline(RTF_BAR, color="gray", ls="--", lw=1, label=f"bar {RTF_BAR:g}x (N = 4)")
        ax.set(xlabel="robots N", ylabel="real-time factor (lock-step)", yscale="log", xticks=ns)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"\nplot: {args.plot}")
    print("\nALL PASS" if ok else "\nSOME FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
