"""The ``dmpc`` command line. Each sub-command lives in a module of :mod:`cosim.commands`.

Exit codes: 0 success, 1 the run failed or ended incomplete, 2 invalid input
(configuration, file, arguments) with one message naming the problem, 130
interrupted. Every error the project raises on purpose is a
:class:`dmpc.errors.DmpcError` carrying its exit code; this is the one place that
turns them into messages and exit codes.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from dmpc.errors import DmpcError

#: modules with a ``register(subparsers)`` function, in help order
COMMANDS = (
    "cosim.commands.run",
    "cosim.commands.fmu",
    "cosim.commands.sim",
    "cosim.commands.agent",
    "cosim.commands.record",
    "cosim.commands.medium",
    "cosim.commands.train",
    "cosim.commands.experiment",
    "cosim.commands.security",
    "cosim.commands.sweep",
    "cosim.commands.codec",
    "cosim.commands.report",
)


def build_parser() -> argparse.ArgumentParser:
    """The whole command line: every sub-command registered by its module."""
    parser = argparse.ArgumentParser(prog="dmpc", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except DmpcError as err:
        print(f"dmpc: {err.kind}: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("dmpc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
