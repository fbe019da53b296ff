"""Cost per message of the netem layer on the receiving side, beside its baseline.

Per message the DDS transport does: take the raw sample, decode it, pass it
through the receiving node's emulated link (``NodeEmulator.receive``), hold it in
the delivery queue, pop it when due. The baseline (same run, same messages) is
the same path without the emulator (decode + queue push/pop): the difference is
what the emulation adds. Profiles: ideal (pure pass-through), lab_wifi (shared
medium, jitter, loss), congested_wifi (Gilbert-Elliott, shared medium).
Bar (issue 4): pass-through overhead ≤ 10 µs per message.

    .venv/bin/python benchmarks/bench_netem.py [--messages 20000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cosim.config import network_mapping
from netem.delivery import DeliveryQueue
from netem.links import NodeEmulator
from netem.messages import Candidate
from netem.settings import NetworkProfile
from netem.wire import decode, encode

BAR_US = 10.0


def load_profile(name: str) -> NetworkProfile:

    return NetworkProfile.model_validate(network_mapping(name))


def per_message_us(fn, n: int, repeats: int = 5) -> float:
    """Best of ``repeats`` passes (the least disturbed by the shared cores), µs per message."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def measure(n: int) -> tuple[float, dict[str, float]]:
    """(baseline µs/message, {profile: µs/message through the emulation})."""
    topo = lambda topic, src: [f"agent{i}" for i in range(4) if f"agent{i}" != src]  # noqa: E731
    data = [encode(Candidate(sender=j % 3 + 1, k=j // 9, p=j % 3, codec=1, model=0, code=bytes(320)))
            for j in range(n)]
    senders = [f"agent{j % 3 + 1}" for j in range(n)]

    def baseline(m: int) -> None:
        q = DeliveryQueue()
        t = 0.0
        for i in range(m):
            msg = decode(Candidate, data[i])
            t += 1e-4
            q.push(t, t, msg)
            q.pop_due(t)

    def through(profile: NetworkProfile):
        def run(m: int) -> None:
            em = NodeEmulator(profile, 0, "agent0", topology=topo)
            q = DeliveryQueue()
            t = 0.0
            for i in range(m):
                msg = decode(Candidate, data[i])
                t += 1e-4
                td = em.receive("candidate", senders[i], t, 364)
                if td is not None:
                    q.push(td if td > t else t, t, msg)
                q.pop_due(t)
        return run

    base = per_message_us(baseline, n)
    return base, {name: per_message_us(through(load_profile(name)), n)
                  for name in ("ideal", "lab_wifi", "congested_wifi")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=20000)
    args = ap.parse_args()
    base, through = measure(args.messages)
    print(f"netem layer, receiving side, {args.messages} candidates per pass (best of 5)")
    print(f"  baseline: decode + delivery queue, no emulation: {base:6.2f} µs/message")
    ok = True
    for name, us in through.items():
        extra = us - base
        line = f"  {name:15s} {us:6.2f} µs/message  (+{extra:5.2f} µs over baseline)"
        if name == "ideal":
            passed = extra <= BAR_US
            ok &= passed
            line += f"  bar ≤ {BAR_US:g} µs pass-through: {'PASS' if passed else 'FAIL'}"
        print(line)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
