"""``dmpc sim CONFIG``: the plant simulator as a process of a DDS run.

It waits (bounded) until every agent and recorder is READY, announces START,
runs the scenario's steps under its pacing (``lockstep`` or ``realtime``) and
announces STOP, which ends the agents and the recorder too. It can run on its
own machine (``--interface``, ``--peer``), like the paper's simulator PC.

Exit codes: 0 done, 1 failed (handshake, input timeout, plant error, stopped by
a failing peer), 2 invalid input, 130 interrupted.
"""

from __future__ import annotations

import argparse

from cosim.commands.dds_options import add_process_arguments, process_options
from cosim.engines.roles import network_of, run_sim_process


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the plant simulator as a DDS process")
    add_process_arguments(p)
    p.add_argument("--input-timeout", type=float, default=None,
                   help="lockstep: bound on waiting for one step's inputs, s "
                        "(default: iterations x policy.max_wait_s + 10)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.config import load_scenario
    from cosim.security import secured

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    return run_sim_process(s, opts, secured(network_of(opts, s.n), s.security), input_timeout_s=args.input_timeout)
