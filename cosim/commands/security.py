"""``dmpc security init DIR --robots N``: the security directory of secured runs (docs/security.md).

Makes an identity CA and a permissions CA, an identity (certificate and key) for
the simulator, every agent, the recorders, the medium relay and the launcher (and
any ``--observer NAME``: may read every topic, write none), and the governance and
permissions documents signed by the permissions CA (:func:`cosim.security.init_security`).
A scenario then names it: ``security: {dir: DIR}``. Exit codes: 0 done, 2 invalid input.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("security", help="DDS Security: make the certificates and signed documents of secured runs")
    ops = p.add_subparsers(dest="operation", required=True, metavar="OPERATION")
    init = ops.add_parser("init", help="make a security directory (CAs, identities, governance, permissions)")
    init.add_argument("dir", help="directory to make (must not exist, or be empty)")
    init.add_argument("--robots", type=int, required=True, help="number of robots (agents 0..N-1)")
    init.add_argument("--recorders", type=int, default=1, help="recorders that may take part (default 1)")
    init.add_argument("--observer", dest="observers", action="append", default=[], metavar="NAME",
                      help="a read-only identity, e.g. for a monitor (repeatable)")
    init.add_argument("--days", type=int, default=365, help="validity of certificates and permissions (default 365)")
    init.add_argument("--force", action="store_true", help="replace the identities and documents in a non-empty DIR")
    init.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cosim.security import init_security

    files = init_security(Path(args.dir), args.robots, args.recorders, args.observers, args.days, args.force)
    ids = sorted(p.name.removesuffix(".pem") for p in files if p.parent.name == "identities"
                 and not p.name.endswith(".key.pem"))
    print(f"security directory: {args.dir} ({len(files)} files; identities: {', '.join(ids)})")
    print(f"use it in a scenario: security: {{dir: {Path(args.dir).absolute()}}}")
    return 0
