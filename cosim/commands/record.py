"""``dmpc record CONFIG``: record every data sample of a DDS run to parquet.

Stand-alone (``--out DIR``) it also collects every process's final report and
writes the whole run directory (trajectory, summary, plots, samples) on its own
machine; under the launcher (``--samples-dir``) it only writes the sample files
and publishes its summary, and the launcher writes the run directory.

Exit codes: 0 done, 1 failed or incomplete, 2 invalid input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import socket
import tempfile
import time
from pathlib import Path

from cosim.commands.dds_options import add_process_arguments, network_of, process_options, terminate_on_sigterm

#: after STOP, bound on waiting for the simulator's and agents' final reports, s
REPORT_TIMEOUT_S = 15.0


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

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    if args.out is not None:
        check_directory(args.out, args.force)
    if not 0 <= args.ident < max(1, opts.recorders):
        raise ConfigError(f"--id {args.ident}: the run has recorders 0..{opts.recorders - 1}")
    return run_recorder_process(s, opts, network_of(opts, s.n), ident=args.ident,
                                out=args.out, samples_dir=args.samples_dir, force=args.force)


def run_recorder_process(s, opts, network, ident: int = 0, out: Path | None = None,
                         samples_dir: Path | None = None, force: bool = False) -> int:
    from cosim.recorder import Recording, assemble_record
    from netem.dds import AGENT, SIM, DdsError, RecorderTap, Roster, RunStopped, clock
    from netem.messages import ReadyState

    terminate_on_sigterm()
    if samples_dir is not None:
        work = Path(samples_dir)
    else:  # a fresh sibling of the run directory, moved into it at the end
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f"{out.name}.samples-", dir=out.parent))
    recording = Recording(work)
    tap = RecorderTap(Roster(s.n, max(1, opts.recorders)), ident, domain_id=opts.domain_id,
                      run_id=opts.run_id, network=network, on_sample=recording.add)
    expected = [(SIM, 0)] + [(AGENT, i) for i in range(s.n)]
    error = None
    code = 0
    t0 = clock()
    try:
        try:
            tap.wait_matched(opts.ready_timeout_s)
            tap.announce(ReadyState.READY)
        except RunStopped as err:  # stopped during start-up: still collect what there is
            error, code = f"stopped during start-up: {err}", 1
        end = t0 + opts.ready_timeout_s + opts.run_timeout(s.duration_s)
        while tap.stop is None and clock() < end:
            tap.idle(0.1)
        if tap.stop is None:
            error, code = f"no STOP within the run bound ({end - t0:.0f} s)", 1
        # reports of everyone who took part (a process never seen will not report)
        report_end = clock() + REPORT_TIMEOUT_S
        while clock() < report_end and any(key not in tap.reports for key in expected if key in tap.peer_states):
            tap.sleep(0.05)
        tap.sleep(0.1)  # stragglers still in flight
        missing = [f"{r} {i}" for r, i in expected if (r, i) not in tap.reports]
        if missing and error is None:
            error, code = f"no final report from {', '.join(missing)}", 1
    except DdsError as err:
        error, code = f"{type(err).__name__}: {err}", 1
    except KeyboardInterrupt:
        error, code = "interrupted", 130
    finally:
        files = recording.close()
        summary = recording.summary(tap.reports)
        try:
            tap.report({"recorder": summary, "error": error, "files": sorted(files),
                        "host": socket.gethostname(), "pid": os.getpid(), "wall_time_s": clock() - t0, "cpu_s": time.process_time()})
            tap.sign_off(error)
        finally:
            reports = dict(tap.reports)
            tap.close()
    if out is not None:
        from cosim.rundir import write_run

        rec = assemble_record(s, reports, error=error)
        rec.extra["recorder"] = summary
        write_run(rec, out, extra_files=files, force=force)
        try:
            work.rmdir()
        except OSError:
            pass
        print(f"run directory: {out}")
        code = code or (0 if rec.complete else 1)
    if error:
        print(f"dmpc record: {error}", flush=True)
    return code
