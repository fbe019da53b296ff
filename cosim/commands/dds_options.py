"""Options shared by the process commands ``dmpc sim``, ``dmpc agent`` and ``dmpc record``.

Every process of one run must agree on: the scenario (file + ``--set``), the DDS
domain id and run id, the network (loopback, or an interface and the peers'
addresses for robots on a real network), and who takes part (``--recorders``).
Kept import-light: ``dmpc`` imports this for every command. What the options
mean at run time is :class:`cosim.engines.roles.ProcessOptions`.
"""

from __future__ import annotations

import argparse

from cosim.engines.roles import READY_TIMEOUT_S, ProcessOptions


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


def process_options(args: argparse.Namespace) -> ProcessOptions:
    """The options of the parsed command line, checked (ConfigError naming the option)."""
    from cosim.config import ConfigError

    if args.recorders < 0:
        raise ConfigError(f"--recorders {args.recorders}: must be ≥ 0")
    if args.ready_timeout <= 0:
        raise ConfigError(f"--ready-timeout {args.ready_timeout}: must be > 0")
    if args.interface != "lo" and not args.peers:
        raise ConfigError(f"--interface {args.interface}: give the other hosts with --peer ADDRESS")
    return ProcessOptions(args.domain, args.run_id, args.interface, tuple(args.peers), args.recorders,
                          args.ready_timeout, args.timeout)


