"""A robot lab in network namespaces: each agent on its own host, linked by a bridge.

Run as root of a fresh user + network namespace (no real privileges needed)::

    unshare --map-root-user --net python tests/netns_lab.py SPEC.json

SPEC.json: ``{"config", "out", "robots", "domain", "run_id", "python", "timeout_s"}``.
The namespace this starts in is the base station: bridge ``br0`` at 10.77.0.254
runs ``dmpc sim`` and ``dmpc record --out``. Robot i gets a network namespace of
its own whose only link is ``eth0`` (10.77.0.<i+1>, a veth into the bridge) and
runs ``dmpc agent --robot i`` there — the commands of the README's "Robots on a
real network", each process with the peer list of its host. Nothing leaves the
namespaces: they are private to this process tree and vanish with it.

Prints one JSON line: the exit codes, and the bytes each robot's link carried.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

BASE = "10.77.0.254"


def robot_address(i: int) -> str:
    return f"10.77.0.{i + 1}"


def sh(*argv: str) -> None:
    subprocess.run(argv, check=True, capture_output=True, text=True)


def make_robot_host(i: int) -> subprocess.Popen:
    """A namespace holder for robot i with eth0 wired into br0."""
    holder = subprocess.Popen(["unshare", "--net", "sleep", "3600"])
    time.sleep(0.05)  # the holder must have unshared before its namespace is addressed
    sh("ip", "link", "add", f"h{i}", "type", "veth", "peer", "name", f"r{i}")
    sh("ip", "link", "set", f"h{i}", "master", "br0", "up")
    sh("ip", "link", "set", f"r{i}", "netns", str(holder.pid))
    inside = ["nsenter", "--target", str(holder.pid), "--net"]
    sh(*inside, "ip", "link", "set", "lo", "up")
    sh(*inside, "ip", "link", "set", f"r{i}", "name", "eth0")
    sh(*inside, "ip", "addr", "add", f"{robot_address(i)}/24", "dev", "eth0")
    sh(*inside, "ip", "link", "set", "eth0", "up")
    return holder


def peers(addresses: list[str]) -> list[str]:
    return [arg for a in addresses for arg in ("--peer", a)]


def link_bytes(interface: str) -> int:
    """Bytes received + sent on an interface of this namespace (/proc/net/dev is per namespace)."""
    for line in open("/proc/net/dev"):
        name, _, counters = line.partition(":")
        if name.strip() == interface:
            c = counters.split()
            return int(c[0]) + int(c[8])
    raise KeyError(interface)


def main(spec_path: str) -> int:
    spec = json.load(open(spec_path))
    n = spec["robots"]
    sh("ip", "link", "set", "lo", "up")
    sh("ip", "link", "add", "br0", "type", "bridge")
    sh("ip", "addr", "add", f"{BASE}/24", "dev", "br0")
    sh("ip", "link", "set", "br0", "up")
    holders = [make_robot_host(i) for i in range(n)]
    robots = [robot_address(i) for i in range(n)]
    cli = [spec["python"], "-m", "cosim.cli"]
    common = [spec["config"], "--domain", str(spec["domain"]), "--run-id", spec["run_id"], "--ready-timeout", "40"]
    base = ["--interface", "br0"] + peers([BASE] + robots)  # sim and recorder share the base host
    procs = {"record": subprocess.Popen(cli + ["record"] + common + ["--out", spec["out"]] + base)}
    for i, h in enumerate(holders):
        others = [BASE] + [a for j, a in enumerate(robots) if j != i]
        procs[f"agent{i}"] = subprocess.Popen(["nsenter", "--target", str(h.pid), "--net"] + cli
                                              + ["agent"] + common + ["--robot", str(i), "--interface", "eth0"]
                                              + peers(others))
    procs["sim"] = subprocess.Popen(cli + ["sim"] + common + base)
    end = time.monotonic() + spec["timeout_s"]
    codes = {}
    try:
        for name, p in procs.items():
            try:
                codes[name] = p.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                codes[name] = None
        # read before the holders go: a robot's namespace takes its veth pair with it
        carried = {f"robot{i}": link_bytes(f"h{i}") for i in range(n)}
    finally:
        for p in list(procs.values()) + holders:
            if p.poll() is None:
                p.kill()
                p.wait()
    print(json.dumps({"exit_codes": codes, "link_bytes": carried}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
