"""The three process roles of a DDS run: the simulator, an agent and the recorder.

``dmpc sim``, ``dmpc agent`` and ``dmpc record`` (:mod:`cosim.commands`) parse
their arguments into :class:`ProcessOptions` and call :func:`run_sim_process`,
:func:`run_agent_process` or :func:`run_recorder_process`; the launcher of
:mod:`cosim.engines.dds` starts exactly those commands as child processes. Each
role wires its DDS transport (:mod:`netem.dds`) to the loop it runs (the
simulator of :mod:`cosim.sim_process`, the agent loop of :mod:`agents.process`,
the recording of :mod:`cosim.recorder`), publishes its final report and signs
off, DONE or FAILED with the reason. Every wait is bounded.

Exit codes: 0 done (or stopped by the run), 1 failed, 130 interrupted.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from dmpc.errors import DmpcError

if TYPE_CHECKING:
    from cosim.config import Scenario

log = logging.getLogger(__name__)

#: default bound on start-up (participant discovery and the ready handshake), s
READY_TIMEOUT_S = 20.0
#: at most this often a PROGRESS command (for the launcher's progress bar), s
PROGRESS_EVERY_S = 0.25
#: after STOP, bound on waiting for the simulator's and agents' final reports, s
REPORT_TIMEOUT_S = 15.0
#: ... once the simulator is lost: the agents notice it as fast and report at once, s
LOST_REPORT_S = 1.5


@dataclass(frozen=True)
class ProcessOptions:
    domain_id: int
    run_id: str
    interface: str
    peers: tuple[str, ...]
    recorders: int
    ready_timeout_s: float
    timeout_s: Optional[float]

    def network(self, n_agents: int):
        from netem.ddsconfig import DdsNetwork

        peers = self.peers or (("127.0.0.1",) if self.interface == "lo" else ())
        return DdsNetwork(self.interface, tuple(peers), max_participants=n_agents + 2 + self.recorders + 4)

    def run_timeout(self, s: Scenario) -> float:
        return self.timeout_s if self.timeout_s is not None else run_timeout(s)


def run_timeout(s: Scenario) -> float:
    """How long a dds run's processes wait before they give up: 3 T + 60 s, and past a runtime limit
    (``max_runtime_s``) if the scenario sets one, so that a run stops at its limit and not at this."""
    return max(3.0 * s.duration_s, s.max_runtime_s or 0.0) + 60.0


def network_of(opts: "ProcessOptions", n_agents: int):
    """The DDS network settings (invalid ones raise DdsConfigError, a ConfigError: exit code 2)."""
    from netem.ddsconfig import check_domain_id

    check_domain_id(opts.domain_id)
    return opts.network(n_agents)


def terminate_on_sigterm() -> None:
    """SIGTERM (the launcher stopping us) unwinds like Ctrl-C, so reports still go out."""
    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)


def _failure(err: BaseException) -> tuple[str, int]:
    """(reason, exit code) of what ended a process: every exception signs off as FAILED with its reason."""
    if isinstance(err, KeyboardInterrupt):
        return "interrupted", 130
    if not isinstance(err, DmpcError):  # a bug: keep its traceback in the process log
        log.error("unexpected failure", exc_info=err)
    return f"{type(err).__name__}: {err}", 1


def _stopped(err) -> tuple[Optional[str], Optional[str], int]:
    """(stopped, error, exit code) of a process the run stopped: a STOP that ends a finished run is no
    failure; one sent because something failed (or Ctrl-C) is, with its reason."""
    if err.reason == "done":
        return str(err), None, 0
    return str(err), f"{type(err).__name__}: {err}", 1


def relayed(s) -> bool:
    """Whether the run's data goes through the medium relay (an emulated network)."""
    return not s.network.is_ideal


def run_sim_process(s, opts: ProcessOptions, network, input_timeout_s: Optional[float] = None) -> int:
    from cosim.plants import make_plant
    from cosim.wiring import initial_poses, make_simulator
    from netem.dds import SimTransport, drive
    from netem.messages import CommandKind, ReadyState
    from netem.topology import AGENT, MEDIUM, RECORDER, Roster

    terminate_on_sigterm()
    roster = Roster(s.n, opts.recorders)
    tr = SimTransport(roster, domain_id=opts.domain_id, run_id=opts.run_id, network=network, relayed=relayed(s))
    last = [0.0]

    def on_step(k: int) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_EVERY_S or k == s.steps:
            last[0] = now
            tr.command(CommandKind.PROGRESS, k)

    error, code, ready, sim = None, 0, {}, None
    try:
        plant = make_plant(s.plant, initial_poses(s), s.controller.dt)
        try:
            sim = make_simulator(s, plant, tr.now, input_timeout_s=input_timeout_s, on_step=on_step)
            ready["matched_s"] = tr.wait_matched(opts.ready_timeout_s)
            tr.announce(ReadyState.READY)
            peers = ([(AGENT, i) for i in range(s.n)] + [(RECORDER, i) for i in range(opts.recorders)]
                     + ([(MEDIUM, 0)] if relayed(s) else []))
            ready["peers_ready_s"] = tr.wait_ready(peers, opts.ready_timeout_s)
            tr.command(CommandKind.START)
            drive(sim.run(), tr)
        finally:
            plant.close()
    except BaseException as err:  # noqa: BLE001 - every failure signs off with its reason
        error, code = _failure(err)
    finally:
        report = sim.result.as_report() if sim is not None else {"steps_done": 0, "error": None}
        if error:
            report["error"] = error
        report.update({"pacing": s.pacing, "cpu_s": time.process_time(), "ready": ready,
                       "published": {"pose": tr.seq.get("pose", 0)}, "host": socket.gethostname(),
                       "pid": os.getpid()})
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


def run_agent_process(s, robot: int, opts: ProcessOptions, network) -> int:
    from agents.report import agent_report
    from cosim.wiring import make_agent_loop
    from netem.dds import AgentTransport, RunStopped, drive
    from netem.messages import ReadyState
    from netem.topology import Roster

    terminate_on_sigterm()
    t_start = time.perf_counter()
    tr = AgentTransport(robot, Roster(s.n, opts.recorders), domain_id=opts.domain_id, run_id=opts.run_id,
                        network=network, relayed=relayed(s))
    error = stopped = loop = None
    code = 0
    ready_s = None
    try:
        loop = make_agent_loop(s, robot, tr.now, start_bound_s=opts.ready_timeout_s)  # compiles/loads the cost
        ready_s = tr.wait_matched(opts.ready_timeout_s)
        tr.announce(ReadyState.READY)
        drive(loop.run(), tr)
        stopped = loop.stopped
        if stopped is None:
            log.warning("agent %d: no STOP within %g s after the last step", robot, loop.linger_s)
    except RunStopped as err:
        stopped, error, code = _stopped(err)
    except BaseException as err:  # noqa: BLE001 - every failure signs off with its reason
        error, code = _failure(err)
    finally:
        report = agent_report(loop.agent, loop.policy, loop.stats) if loop is not None else {"robot": robot}
        report.update({
            "error": error,
            "stopped": stopped,
            "ready_s": ready_s,
            "process_wall_time_s": time.perf_counter() - t_start,
            "round_ms_max": 1e3 * max(loop.stats.round_s) if loop is not None and loop.stats.round_s else None,
            "cpu_s": time.process_time(),
            "payload_bytes": loop.agent.codec.payload_bytes if loop is not None else 0,
            "published": {t: n for t, n in tr.seq.items() if t in ("candidate", "input")},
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


def run_medium_process(s, opts: ProcessOptions, network) -> int:
    """The medium relay of an emulated network (:mod:`netem.relay`)."""
    from netem.messages import ReadyState
    from netem.relay import MediumRelay
    from netem.topology import Roster

    terminate_on_sigterm()
    relay = MediumRelay(Roster(s.n, opts.recorders), s.network, s.seed, s.controller.dt,
                        domain_id=opts.domain_id, run_id=opts.run_id, network=network)
    error, code = None, 0
    t0 = time.perf_counter()
    try:
        relay.wait_matched(opts.ready_timeout_s)
        relay.announce(ReadyState.READY)
        error = relay.serve(opts.ready_timeout_s + opts.run_timeout(s))
        code = 1 if error else 0
    except BaseException as err:  # noqa: BLE001 - every failure signs off with its reason
        error, code = _failure(err)
    finally:
        try:
            relay.report({"network": relay.stats(), "error": error, "host": socket.gethostname(),
                          "pid": os.getpid(), "wall_time_s": time.perf_counter() - t0,
                          "cpu_s": time.process_time()})
            relay.sign_off(error)
        finally:
            relay.close()
    if error:
        print(f"dmpc medium: {error}", flush=True)
    return code


def run_recorder_process(s, opts, network, ident: int = 0, out: Path | None = None,
                         samples_dir: Path | None = None, force: bool = False) -> int:
    from cosim.recorder import Recording, assemble_record
    from netem.dds import RecorderTap, RunStopped, clock
    from netem.messages import ReadyState
    from netem.topology import AGENT, MEDIUM, SIM, Roster

    terminate_on_sigterm()
    if samples_dir is not None:
        work = Path(samples_dir)
    else:  # a fresh sibling of the run directory, moved into it at the end
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f"{out.name}.samples-", dir=out.parent))
    recording = Recording(work)
    tap = RecorderTap(Roster(s.n, max(1, opts.recorders)), ident, domain_id=opts.domain_id,
                      run_id=opts.run_id, network=network, relayed=relayed(s), on_sample=recording.add)
    expected = [(SIM, 0)] + [(AGENT, i) for i in range(s.n)] + ([(MEDIUM, 0)] if relayed(s) else [])
    error = None
    code = 0
    t0 = clock()
    try:
        try:
            tap.wait_matched(opts.ready_timeout_s)
            tap.announce(ReadyState.READY)
        except RunStopped as err:  # stopped during start-up: still collect what there is
            error, code = f"stopped during start-up: {err}", 1
        end = t0 + opts.ready_timeout_s + opts.run_timeout(s)
        while tap.stop is None and tap.lost is None and clock() < end:
            tap.idle(0.1)
            recording.tick()
        if tap.lost is not None:  # the simulator died: no STOP and no report will come from it
            error, code = f"PeerLost: {tap.name}: {tap.lost}", 1
            expected = [key for key in expected if key != (SIM, 0)]
        elif tap.stop is None:
            error, code = f"no STOP within the run bound ({end - t0:.0f} s)", 1
        # reports of everyone who took part (a process never seen will not report)
        report_end = clock() + (LOST_REPORT_S if tap.lost else REPORT_TIMEOUT_S)
        while clock() < report_end and any(key not in tap.reports for key in expected if key in tap.peer_states):
            tap.sleep(0.05)
            if tap.lost is not None and (SIM, 0) in expected:  # lost while waiting: it will not report
                expected.remove((SIM, 0))
                report_end = min(report_end, clock() + LOST_REPORT_S)
        tap.sleep(0.1)  # stragglers still in flight
        missing = [f"{r} {i}" for r, i in expected if (r, i) not in tap.reports]
        if missing and error is None:
            error, code = f"no final report from {', '.join(missing)}", 1
    except BaseException as err:  # noqa: BLE001 - every failure signs off with its reason
        error, code = _failure(err)
    finally:
        files = recording.close()
        # a process of the run that was seen but never reported (killed) still sent its own samples
        took_part = {**{p: {} for p in tap.peer_states if p[0] in (SIM, AGENT)}, **tap.reports}
        summary = recording.summary(took_part)
        files = recording.separate_foreign(files, took_part)  # a stranger's samples kept apart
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
        if (SIM, 0) not in reports:
            recover_trajectory(rec, files)
        rec.recorder = summary
        rec.faults = faults_section(s, reports, [], summary)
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


def recover_trajectory(rec, files: dict[str, Path]) -> None:
    """The simulator left no report (it was killed): take the trajectory of ``rec`` from the recorder's
    samples. z(k) of every robot is published at the start of step k, so the steps done are those up to
    the last k whose poses, and all before it, are in; inputs and costs are those the agents sent (a
    held input, :class:`cosim.sim_process.FaultSettings`, is not in them)."""
    import pandas as pd

    s = rec.scenario
    pose_file, input_file = files.get("samples_pose.parquet"), files.get("samples_input.parquet")
    if pose_file is None or not Path(pose_file).is_file():
        return
    poses = pd.read_parquet(pose_file).drop_duplicates(["k", "robot"])  # re-sends
    poses = poses[(poses.k >= 0) & (poses.k <= s.steps) & (poses.robot >= 0) & (poses.robot < s.n)]
    per_step = poses.groupby("k").robot.nunique()
    full = set(per_step[per_step == s.n].index)
    kk = 0
    while kk in full:  # poses 0..kk-1 all in
        kk += 1
    if kk == 0:
        return
    done = poses[poses.k < kk]
    rec.poses[done.k.to_numpy(), done.robot.to_numpy()] = done[["x", "y", "theta"]].to_numpy()
    if input_file is not None and Path(input_file).is_file():
        inputs = pd.read_parquet(input_file).drop_duplicates(["k", "robot"])
        inputs = inputs[(inputs.k >= 0) & (inputs.k < kk - 1) & (inputs.robot >= 0) & (inputs.robot < s.n)]
        k, r = inputs.k.to_numpy(), inputs.robot.to_numpy()
        rec.inputs[k, r] = inputs[["v", "omega"]].to_numpy()
        rec.costs[k, r] = inputs.cost.to_numpy()
    rec.steps_done = kk - 1
    note = f"trajectory of {kk - 1} steps recovered from the recorder's samples"
    rec.error = f"{rec.error}; {note}" if rec.error else note


def faults_section(s, reports: dict, events: list[dict], recorder: Optional[dict]) -> dict:
    """The run's ``faults`` section (:mod:`cosim.summary`): what a lost robot means (the scenario's),
    what the simulator saw (robots lost and rejoined, steps whose input was held per robot; None without
    its report), the processes that ended early (``events`` of the launcher) and whether the recorder
    captured everything."""
    sim = reports.get(("sim", 0))
    robots = list(sim.get("faults", [])) if sim else []
    return {
        "on_lost_robot": s.faults.on_lost_robot,
        "hold_s": s.faults.hold_s,
        "lost_robots": sorted({e["robot"] for e in robots if e.get("event") == "lost"}),
        "robots": robots,
        "held_inputs": list(sim.get("held_inputs", [])) if sim else None,
        "processes": list(events),
        "capture_complete": bool(recorder and recorder.get("complete_capture")),
    }
