"""``dmpc record CONFIG``: record every data sample of a DDS run to parquet.

Stand-alone (``--out DIR``) it also collects every process's final report and
writes the whole run directory (trajectory, summary, plots, samples) on its own
machine; under the launcher (``--samples-dir``) it only writes the sample files
and publishes its summary, and the launcher writes the run directory.

Exit codes: 0 done, 1 failed or incomplete, 2 invalid input, 130 interrupted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.commands.dds_options import add_process_arguments, process_options
from cosim.engines.roles import network_of, run_recorder_process


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record a DDS run's samples (and write its run directory)")
    add_process_arguments(p)
    p.add_argument("--id", dest="ident", type=int, default=0, help="recorder index (default 0)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", type=Path, help="write the whole run directory here")
    g.add_argument("--samples-dir", type=Path, help="only write the sample files here (launcher)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier run directory of dmpc at --out (never other files)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.config import ConfigError, load_scenario
    from cosim.outputs import check_directory
    from cosim.security import secured

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    if args.out is not None:
        check_directory(args.out, args.force)
    if not 0 <= args.ident < max(1, opts.recorders):
        raise ConfigError(f"--id {args.ident}: the run has recorders 0..{opts.recorders - 1}")
    return run_recorder_process(s, opts, secured(network_of(opts, s.n), s.security), ident=args.ident,
                                out=args.out, samples_dir=args.samples_dir, force=args.force)
