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
import os
import socket
import time

from cosim.commands.dds_options import add_process_arguments, network_of, process_options, terminate_on_sigterm

#: at most this often a PROGRESS command (for the launcher's progress bar), s
PROGRESS_EVERY_S = 0.25


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the plant simulator as a DDS process")
    add_process_arguments(p)
    p.add_argument("--input-timeout", type=float, default=None,
                   help="lockstep: bound on waiting for one step's inputs, s "
                        "(default: iterations x policy.max_wait_s + 10)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.config import load_scenario

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    return run_sim_process(s, opts, network_of(opts, s.n), input_timeout_s=args.input_timeout)


def run_sim_process(s, opts, network, input_timeout_s=None) -> int:
    from cosim.plants import PlantError, make_plant
    from cosim.sim_process import InputTimeout, Simulator
    from cosim.wiring import initial_poses
    from netem.dds import AGENT, RECORDER, DdsError, Roster, RunStopped, SimTransport
    from netem.messages import CommandKind, ReadyState

    terminate_on_sigterm()
    c, net = s.controller, s.network
    roster = Roster(s.n, opts.recorders)
    tr = SimTransport(roster, profile=net, seed=s.seed, domain_id=opts.domain_id, run_id=opts.run_id,
                      network=network)
    last = [0.0]

    def on_step(k: int) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_EVERY_S or k == s.steps:
            last[0] = now
            tr.command(CommandKind.PROGRESS, k)

    error = None
    code = 0
    ready = {}
    sim = None
    try:
        plant = make_plant(s.plant, initial_poses(s), c.dt)
        sim = Simulator(plant, tr, n=s.n, steps=s.steps, dt=c.dt, pacing=s.pacing,
                        input_timeout_s=input_timeout_s or c.iterations * s.policy.max_wait_s + 10.0,
                        pose_resend_s=(s.policy.resend_ms / 1e3) if net.can_lose and "pose" in net.topics else None,
                        on_step=on_step)
        try:
            ready["matched_s"] = tr.wait_matched(opts.ready_timeout_s)
            tr.announce(ReadyState.READY)
            peers = [(AGENT, i) for i in range(s.n)] + [(RECORDER, i) for i in range(opts.recorders)]
            ready["peers_ready_s"] = tr.wait_ready(peers, opts.ready_timeout_s)
            tr.command(CommandKind.START)
            sim.run()
        finally:
            plant.close()
    except (DdsError, InputTimeout, PlantError, RunStopped) as err:
        error, code = f"{type(err).__name__}: {err}", 1
    except KeyboardInterrupt:
        error, code = "interrupted", 130
    finally:
        report = sim.result.as_report() if sim is not None else {"steps_done": 0, "error": None}
        if error:
            report["error"] = error
        report.update({
            "pacing": s.pacing,
            "cpu_s": time.process_time(),
            "ready": ready,
            "published": {"pose": tr.seq.get("pose", 0)},
            "netem": tr.netem_stats(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
        })
        if sim is not None and sim.result.step_wall_s:
            report["step_ms_mean"] = 1e3 * sum(sim.result.step_wall_s) / len(sim.result.step_wall_s)
        try:
            tr.report(report)
            tr.command(CommandKind.STOP, report["steps_done"], error or "done")
            tr.sign_off(error)
        finally:
            tr.close()
    if error:
        print(f"dmpc sim: {error}", flush=True)
    return code
