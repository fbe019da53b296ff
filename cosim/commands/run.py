"""``dmpc run CONFIG``: one scenario on its engine, into one run directory."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cosim.config import load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a scenario and write its run directory")
    p.add_argument("config", help="scenario YAML file")
    p.add_argument("--out", type=Path, help="run directory, new or empty (default: results/runs/<name>, "
                                            "or <name>-1, -2, ... if that exists)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier run directory of dmpc at --out (never other files)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a field, e.g. --set codec.name=autoencoder (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.outputs import check_directory, free_directory
    from cosim.runner import run_scenario

    s = load_scenario(args.config, args.overrides)
    out = args.out or free_directory(Path("results") / "runs" / s.name)
    check_directory(out, args.force)  # before the run, not after it
    rec, path = run_scenario(s, out, progress=not args.quiet, force=args.force)
    sm = rec.summary()
    keys = ("complete", "steps", "final_cost", "final_position_error_m", "received_fraction",
            "wall_time_s", "real_time_factor")
    print(json.dumps({k: sm[k] for k in keys}, indent=None))
    print(f"run directory: {path}")
    return 0 if rec.complete else 1
