"""``dmpc medium CONFIG``: the medium relay of a DDS run on an emulated network.

Started by the launcher (``dmpc run`` with ``engine: dds``) whenever the
scenario's network is not ideal: it holds the one network model every sample of
the run passes through (:mod:`netem.relay`). Exit codes: 0 done, 1 failed,
2 invalid input, 130 interrupted.
"""

from __future__ import annotations

import argparse

from cosim.commands.dds_options import add_process_arguments, process_options
from cosim.engines.roles import network_of, run_medium_process


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("medium", help="relay a DDS run's samples through its emulated network")
    add_process_arguments(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.config import load_scenario
    from cosim.security import secured

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    return run_medium_process(s, opts, secured(network_of(opts, s.n), s.security))
