"""The ``dmpc`` command line. Each sub-command lives in a module of :mod:`cosim.commands`.

Exit codes: 0 success, 1 the run failed or ended incomplete, 2 invalid input
(configuration, file, arguments) with one message naming the problem.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from agents.codecs import CodecError
from cosim.config import ConfigError

#: modules with a ``register(subparsers)`` function, in help order
COMMANDS = (
    "cosim.commands.run",
    "cosim.commands.fmu",
    "cosim.commands.sim",
    "cosim.commands.agent",
    "cosim.commands.record",
    "cosim.commands.train",
    "cosim.commands.experiment",
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dmpc", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except (ConfigError, CodecError) as err:  # bad scenario, file or model: named, exit 2
        print(f"dmpc: invalid input: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
