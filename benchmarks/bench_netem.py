"""Cost per message of the network model (netem.network.Network), beside its baseline.

Per sample both engines do: offer it to the run's Network at its send time (one
call, every receiver decided), then take the deliveries out in time order. The
baseline (same run, same samples) is what any transport does anyway: a heap
push and pop per receiver. The difference is what the model adds. Profiles:
ideal (nothing emulated but the bookkeeping), lab_wifi (shared medium, jitter,
loss), congested_wifi (Gilbert-Elliott loss, shared medium), paper_wifi (the analytic
802.11n channel of netem/wifi.py, multicast through the AP), an 802.11g ad-hoc channel with one
unicast copy per reader, and lab_wifi with an outage window and per-link overrides. Four agents: each candidate has three receivers.

    .venv/bin/python benchmarks/bench_netem.py [--messages 20000]
"""

from __future__ import annotations

import argparse
import heapq
import time
from pathlib import Path

import numpy as np

import netem
from cosim.config import network_mapping
from netem.messages import Candidate
from netem.network import Network
from netem.settings import NetworkProfile, WifiMedium
from netem.topology import Roster
from netem.wifi import WifiChannel

BAR_US = 5.0  # the model's cost per message (issue 9)


def per_message_us(fn, n: int, repeats: int = 5) -> float:
    """Best of ``repeats`` passes of this thread's CPU time (the least disturbed by the shared cores: the
    wall clock counts the other processes' turns too), µs per message."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.thread_time()
        fn(n)
        best = min(best, (time.thread_time() - t0) / n)
    return best * 1e6


def profiles() -> dict[str, NetworkProfile]:
    names = ("ideal", "lab_wifi", "congested_wifi", "paper_wifi")
    out = {name: NetworkProfile.model_validate(network_mapping(name)) for name in names}
    out["802.11g unicast (wifi)"] = NetworkProfile.model_validate({"shared_medium": {
        "model": "wifi", "standard": "g", "data_rate_mbps": 54.0, "background_stations": 10,
        "background_load": 0.3}, "queue_packets": 100})
    out["lab_wifi + events"] = out["lab_wifi"].model_copy(update={
        "links": NetworkProfile.model_validate({"links": [{"robot": 1, "delay_ms": 5.0}]}).links,
        "events": NetworkProfile.model_validate({"events": [{"start_s": 10, "end_s": 20, "robot": 2, "outage": True}]}).events,
    })
    return out


def measure(n: int) -> tuple[float, dict[str, float]]:
    """(baseline µs/message, {profile: µs/message through the model})."""
    roster = Roster(4, 0)
    msgs = [Candidate(sender=j % 4, k=j // 12, p=j % 3, codec=1, model=0, code=bytes(320)) for j in range(n)]
    sizes = 352

    def baseline(m: int) -> None:
        heap: list = []
        for j in range(m):
            t = j * 1e-3
            for r in range(3):
                heapq.heappush(heap, (t, j * 3 + r, msgs[j]))
            while heap and heap[0][0] <= t:
                heapq.heappop(heap)

    out = {}
    for name, prof in profiles().items():
        def through(m: int, prof=prof) -> None:
            net = Network(prof, 0, roster, dt=0.25)
            for j in range(m):
                t = j * 1e-3
                net.send(t, "candidate", f"agent{j % 4}", msgs[j], sizes)
                while net.run_until(t):
                    pass
        out[name] = per_message_us(through, n)
    return per_message_us(baseline, n), out


def measure_channel(n: int) -> dict[str, float]:
    """µs per message of the analytic 802.11 channel alone (WifiChannel.transmit, 3 receivers)."""
    cases = {"802.11n multicast via the AP (paper_wifi)": (network_mapping("paper_wifi")["shared_medium"], True),
             "802.11g ad hoc, 3 unicast copies": ({"model": "wifi", "standard": "g", "background_stations": 10,
                                                   "background_load": 0.3}, False)}
    out = {}
    for name, (doc, multicast) in cases.items():
        def through(m: int, doc=doc, multicast=multicast) -> None:
            ch = WifiChannel(WifiMedium.model_validate(doc), ["agent0", "agent1", "agent2", "agent3", "sim"], 0, 100)
            names = ch.stations[:4]
            dsts = [[d for d in names if d != src] for src in names]
            for j in range(m):
                ch.transmit(j * 1e-3, names[j % 4], 468, dsts[j % 4], multicast)
        out[name] = per_message_us(through, n)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=20000)
    args = ap.parse_args()
    base, through = measure(args.messages)
    print(f"{args.messages} candidates from 4 agents (3 receivers each), 1 ms apart; best of 5 passes")
    print(f"  (the model measured: {Path(netem.__file__).parent})")  # a checkout's own, or an installed one
    print(f"  {'baseline: heap push/pop per receiver':44s} {base:7.2f} µs/message")
    ok = True
    for name, us in through.items():
        print(f"  {'network model, ' + name:44s} {us:7.2f} µs/message   (+{us - base:.2f} over the baseline)")
        ok &= us - base <= BAR_US
    for name, us in measure_channel(args.messages).items():
        print(f"  {'analytic channel, ' + name:44s} {us:7.2f} µs/message   ({us / base:.1f}x the baseline)")
        ok &= us <= BAR_US
    print(f"bar: the model adds ≤ {BAR_US:g} µs per message: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
