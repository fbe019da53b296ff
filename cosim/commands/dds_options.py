"""Options shared by the process commands ``dmpc sim``, ``dmpc agent`` and ``dmpc record``.

Every process of one run must agree on: the scenario (file + ``--set``), the DDS
domain id and run id, the network (loopback, or an interface and the peers'
addresses for robots on a real network), and who takes part (``--recorders``).
Kept import-light: ``dmpc`` imports this for every command.
"""

from __future__ import annotations

import argparse
import signal
from dataclasses import dataclass
from typing import Optional

#: default bound on start-up (participant discovery and the ready handshake), s
READY_TIMEOUT_S = 20.0


def add_process_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="scenario YAML file (the same for every process of the run)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field (repeatable; the same for every process)")
    p.add_argument("--domain", type=int, required=True, help="DDS domain id of the run (0..232)")
    p.add_argument("--run-id", default="", help="run id: the DDS partition of the run (default: none)")
    p.add_argument("--interface", default="lo",
                   help="network interface (default lo: loopback only); e.g. wlan0 on a robot")
    p.add_argument("--peer", dest="peers", action="append", default=[], metavar="ADDRESS",
                   help="address of another host of the run (repeatable; default 127.0.0.1 on lo)")
    p.add_argument("--recorders", type=int, default=1,
                   help="recorders taking part (the handshake waits for them; default 1)")
    p.add_argument("--ready-timeout", type=float, default=READY_TIMEOUT_S,
                   help=f"bound on start-up, s (default {READY_TIMEOUT_S:g})")
    p.add_argument("--timeout", type=float, default=None,
                   help="bound on the whole run, s (default: 3 x duration + 60)")


@dataclass(frozen=True)
class ProcessOptions:
    domain_id: int
    run_id: str
    interface: str
    peers: tuple[str, ...]
    recorders: int
    ready_timeout_s: float
    timeout_s: Optional[float]

    def network(self, n_agents: int):
        from netem.ddsconfig import DdsNetwork

        peers = self.peers or (("127.0.0.1",) if self.interface == "lo" else ())
        return DdsNetwork(self.interface, tuple(peers), max_participants=n_agents + 2 + self.recorders + 4)

    def run_timeout(self, duration_s: float) -> float:
        return self.timeout_s if self.timeout_s is not None else 3.0 * duration_s + 60.0


def process_options(args: argparse.Namespace) -> ProcessOptions:
    from cosim.config import ConfigError

    if args.recorders < 0:
        raise ConfigError(f"--recorders {args.recorders}: must be ≥ 0")
    if args.ready_timeout <= 0:
        raise ConfigError(f"--ready-timeout {args.ready_timeout}: must be > 0")
    if args.interface != "lo" and not args.peers:
        raise ConfigError(f"--interface {args.interface}: give the other hosts with --peer ADDRESS")
    return ProcessOptions(args.domain, args.run_id, args.interface, tuple(args.peers), args.recorders,
                          args.ready_timeout, args.timeout)


def network_of(opts: ProcessOptions, n_agents: int):
    """The DDS network settings (invalid ones raise DdsConfigError, a ConfigError: exit code 2)."""
    from netem.ddsconfig import check_domain_id

    check_domain_id(opts.domain_id)
    return opts.network(n_agents)


def terminate_on_sigterm() -> None:
    """SIGTERM (the launcher stopping us) unwinds like Ctrl-C, so reports still go out."""
    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)
