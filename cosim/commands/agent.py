"""``dmpc agent CONFIG --robot I``: robot I's controller as a process of a DDS run.

The same program runs under the launcher (``dmpc run`` with ``engine: dds``) and
on its own, e.g. on a Raspberry Pi of a robot::

    dmpc agent scenario.yaml --robot 2 --domain 7 --interface wlan0 --peer 192.168.1.10 ...

Exit codes: 0 done (or stopped by the run), 1 failed (handshake, timeout, error),
2 invalid input, 130 interrupted.
"""

from __future__ import annotations

import argparse

from cosim.commands.dds_options import add_process_arguments, process_options
from cosim.engines.roles import network_of, run_agent_process


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agent", help="run one robot's controller as a DDS process")
    add_process_arguments(p)
    p.add_argument("--robot", type=int, required=True, help="robot index i (0-based)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.config import ConfigError, load_scenario
    from cosim.security import secured

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    if not 0 <= args.robot < s.n:
        raise ConfigError(f"--robot {args.robot}: the scenario has robots 0..{s.n - 1}")
    return run_agent_process(s, args.robot, opts, secured(network_of(opts, s.n), s.security))
