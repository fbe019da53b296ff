"""``dmpc agent CONFIG --robot I``: robot I's controller as a process of a DDS run.

The same program runs under the launcher (``dmpc run`` with ``engine: dds``) and
on its own, e.g. on a Raspberry Pi of a robot::

    dmpc agent scenario.yaml --robot 2 --domain 7 --interface wlan0 --peer 192.168.1.10 ...

Exit codes: 0 done (or stopped by the run), 1 failed (handshake, timeout, error),
2 invalid input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import time

from cosim.commands.dds_options import add_process_arguments, network_of, process_options, terminate_on_sigterm

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agent", help="run one robot's controller as a DDS process")
    add_process_arguments(p)
    p.add_argument("--robot", type=int, required=True, help="robot index i (0-based)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from cosim.config import ConfigError, load_scenario

    s = load_scenario(args.config, args.overrides)
    opts = process_options(args)
    if not 0 <= args.robot < s.n:
        raise ConfigError(f"--robot {args.robot}: the scenario has robots 0..{s.n - 1}")
    return run_agent_process(s, args.robot, opts, network_of(opts, s.n))


def run_agent_process(s, robot: int, opts, network) -> int:
    from agents.codecs import CodecError
    from agents.policies import CommunicationTimeout, make_policy
    from agents.process import AgentLoop, PoseTimeout, agent_stats
    from cosim.wiring import make_agent
    from netem.dds import AgentTransport, DdsError, Roster, RunStopped
    from netem.messages import ReadyState

    terminate_on_sigterm()
    t_start = time.perf_counter()
    agent = make_agent(s, robot)  # compiles/loads the cost before the handshake
    policy = make_policy(s.policy, s.controller)
    c, net = s.controller, s.network
    tr = AgentTransport(robot, Roster(s.n, opts.recorders), profile=net, seed=s.seed,
                        domain_id=opts.domain_id, run_id=opts.run_id, network=network)
    per_step_bound = c.iterations * s.policy.max_wait_s + 10.0
    loop = AgentLoop(agent, policy, tr, steps=s.steps, iterations=c.iterations,
                     first_pose_timeout_s=opts.ready_timeout_s + per_step_bound, pose_timeout_s=per_step_bound,
                     # while waiting for the next poses, re-send only what someone may be stuck on:
                     # lock-step, the simulator waits for every input (realtime: it holds the last one);
                     # with "wait", a peer waits for our last candidate (no-wait peers have deadlines)
                     resend_s=(s.policy.resend_ms / 1e3) if net.can_lose else None,
                     resend_input="input" in net.topics and s.pacing == "lockstep",
                     resend_candidate="candidate" in net.topics and s.policy.name == "wait")
    error = stopped = None
    code = 0
    ready_s = None
    try:
        ready_s = tr.wait_matched(opts.ready_timeout_s)
        tr.announce(ReadyState.READY)
        loop.run()
        cmd = loop.linger(tr.wait_stop, per_step_bound)
        stopped = cmd.reason if cmd is not None else None
        if cmd is None:
            log.warning("agent %d: no STOP within %g s after the last step", robot, per_step_bound)
    except RunStopped as err:
        stopped = str(err)
    except (DdsError, PoseTimeout, CommunicationTimeout, CodecError) as err:
        error, code = f"{type(err).__name__}: {err}", 1
    except KeyboardInterrupt:
        error, code = "interrupted", 130
    finally:
        report = agent_stats(agent, policy)
        report.update(loop.stats.as_dict())
        report.update({
            "error": error,
            "stopped": stopped,
            "ready_s": ready_s,
            "process_wall_time_s": time.perf_counter() - t_start,
            "cpu_s": time.process_time(),
            "payload_bytes": agent.codec.payload_bytes,
            "published": {t: n for t, n in tr.seq.items() if t in ("candidate", "input")},
            "netem": tr.netem_stats(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
        })
        try:
            tr.report(report)
            tr.sign_off(error)
        finally:
            tr.close()
    if error:
        print(f"dmpc agent {robot}: {error}", flush=True)
    return code
