"""The DDS engine: the simulator, N agents and a recorder as separate processes.

:func:`run_dds` is the launcher behind ``dmpc run`` with ``engine: dds``:

1. leases a DDS domain id no other run on this host uses, makes a run id (the
   DDS partition) and writes the resolved scenario for the children;
2. builds the compiled cost once (the agents then only load it);
3. starts ``dmpc record``, ``dmpc agent --robot i`` (i = 0..N-1) and ``dmpc sim``
   as child processes (their own session, so a terminal Ctrl-C reaches only the
   launcher; they die with it if it is killed: PR_SET_PDEATHSIG), each logging to
   ``logs/<name>.log`` of the run directory;
   (and ``dmpc medium`` when the network is emulated: the relay holding its model);
4. supervises them: progress from the simulator's PROGRESS commands, readiness
   from the ready topic; if a child fails, the whole run times out, or Ctrl-C,
   it publishes STOP (everyone reports and exits), waits ``grace_s``, then
   SIGTERM, then SIGKILL — no orphans, every wait bounded;
5. assembles one :class:`cosim.record.RunRecord` from the processes' final reports
   (received over DDS), with the recorder's sample files and the logs; without the
   simulator's report (it was killed) the trajectory comes from the recorder's samples.

Faults (docs/architecture.md, faults). Under ``faults.on_lost_robot: carry_on`` an
agent that dies does not stop the run (the simulator holds, then stops its robot);
nor does the recorder ever (an observer). Every such exit is an event of the run's
``faults`` section. Tests inject faults through ``monitor``: a callback the
supervisor calls about every 50 ms with the :class:`LaunchedRun` (progress, the
children's pids, :meth:`LaunchedRun.signal` and :meth:`LaunchedRun.restart`).
"""

from __future__ import annotations

import atexit
import ctypes
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Optional

from cosim.config import Scenario, dump_scenario
from cosim.engines.roles import READY_TIMEOUT_S, faults_section, recover_trajectory, relayed, run_timeout
from cosim.record import RunRecord
from cosim.recorder import assemble_record, merge_parts
from cosim.security import run_nodes, secured
from netem.dds import LauncherNode, clock
from netem.ddsconfig import DdsNetwork, DomainLease
from netem.messages import CommandKind, ReadyState
from netem.topology import AGENT, MEDIUM, RECORDER, SIM, Roster, node_name

Progress = Callable[[int], None]
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:  # pragma: no cover - not Linux
        pass


class _Child:
    def __init__(self, name: str, argv: list[str], log: Path, env: dict):
        self.name = name
        self.log = log
        self._fh = log.open("wb")
        self.proc = subprocess.Popen(argv, stdout=self._fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=env, start_new_session=True, preexec_fn=_die_with_parent)

    def poll(self) -> Optional[int]:
        return self.proc.poll()

    def tail(self, lines: int = 8) -> str:
        try:
            text = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:  # pragma: no cover - just exited
                pass

    def close(self) -> None:
        self._fh.close()


class LaunchedRun:
    """What a ``monitor`` of :func:`run_dds` sees of a running run, and the faults it may inject."""

    def __init__(self, node: LauncherNode, children: list[_Child], env: dict, logs: Path, t_launch: float):
        self.node, self.children, self._env, self._logs, self.t_launch = node, children, env, logs, t_launch
        self.samples = logs.parent / "samples"  # where the recorder writes (its part files while it runs)
        self.argv: dict[str, list[str]] = {ch.name: ch.proc.args for ch in children}

    @property
    def k(self) -> int:
        """Steps the simulator announced done (PROGRESS)."""
        return self.node.progress_k

    @property
    def domain_id(self) -> int:
        return self.node.domain_id

    @property
    def run_id(self) -> str:
        return self.node.run_id

    def pids(self) -> dict[str, int]:
        """Child name -> pid of every child still running."""
        return {ch.name: ch.proc.pid for ch in self.children if ch.poll() is None}

    def signal(self, name: str, sig: int) -> None:
        """Send ``sig`` to child ``name`` (e.g. SIGKILL, SIGSTOP, SIGCONT)."""
        next(ch for ch in self.children if ch.name == name).signal(sig)

    def restart(self, name: str) -> str:
        """Start child ``name`` again with the same command (run id, domain); returns the new child's name."""
        again = sum(ch.name.split("#")[0] == name for ch in self.children) + 1
        new = f"{name}#{again}"
        self.children.append(_Child(new, self.argv[name], self._logs / f"{new}.log", self._env))
        return new


Monitor = Callable[[LaunchedRun], None]


def _prebuild_cost(s: Scenario) -> None:
    from agents.costfn import build_library

    c = s.controller
    build_library(s.n, c.horizon, c.dt, c.cost_variant)


def run_dds(s: Scenario, progress: Optional[Progress] = None, *, domain_id: Optional[int] = None,
            ready_timeout_s: float = READY_TIMEOUT_S, timeout_s: Optional[float] = None,
            grace_s: float = 5.0, python: str = sys.executable, work_dir: Optional[Path] = None,
            monitor: Optional[Monitor] = None) -> RunRecord:
    """Run scenario ``s`` as separate processes over DDS on loopback; a failure sets ``record.error``.
    ``monitor``: called about every 50 ms while the run goes (tests inject faults with it).

    The processes' logs and the recorder's files go to a fresh directory below ``work_dir`` (default the
    temp directory; :func:`cosim.runner.run_scenario` puts it beside the run directory, so that even a
    launcher killed with SIGKILL leaves its data where the user looks). SIGTERM ends the run like Ctrl-C:
    the run directory is still written, marked incomplete."""
    timeout_s = timeout_s if timeout_s is not None else run_timeout(s)
    roster = Roster(s.n, recorders=1)
    # security: refused without the plugins and checked for every node before anything starts
    network = secured(DdsNetwork.loopback(roster.agents + 2 + roster.recorders + 4), s.security, run_nodes(s))
    if work_dir is not None:
        Path(work_dir).mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".dmpc-dds-{s.name}-", dir=work_dir))
    atexit.register(shutil.rmtree, work, ignore_errors=True)
    previous = signal.signal(signal.SIGTERM, _interrupt) if _main_thread() else None
    (work / "logs").mkdir()
    (work / "samples").mkdir()
    cfg = work / "config.yaml"
    cfg.write_text(dump_scenario(s))
    _prebuild_cost(s)
    run_id = secrets.token_hex(6)
    children: list[_Child] = []
    events: list[dict] = []  # fault events the launcher saw: children that exited early
    failure: Optional[str] = None
    t0, started_unix = clock(), time.time()
    with DomainLease(domain_id) as lease:
        node = LauncherNode(roster, domain_id=lease.domain_id, run_id=run_id, network=network)
        common = ["--domain", str(lease.domain_id), "--run-id", run_id, "--ready-timeout", f"{ready_timeout_s:g}",
                  "--timeout", f"{timeout_s:g}"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        cli = [python, "-m", "cosim.cli"]
        try:
            t_launch = clock()
            children.append(_Child("recorder", cli + ["record", str(cfg), "--samples-dir", str(work / "samples")]
                                   + common, work / "logs" / "recorder.log", env))
            if relayed(s):  # an emulated network: its one model lives in the medium relay
                children.append(_Child("medium", cli + ["medium", str(cfg)] + common, work / "logs" / "medium.log",
                                       env))
            for i in range(s.n):
                children.append(_Child(f"agent{i}", cli + ["agent", str(cfg), "--robot", str(i)] + common,
                                       work / "logs" / f"agent{i}.log", env))
            children.append(_Child("sim", cli + ["sim", str(cfg)] + common, work / "logs" / "sim.log", env))
            run = LaunchedRun(node, children, env, work / "logs", t_launch)
            failure = _supervise(run, s, progress, timeout_s, grace_s, monitor, events)
        except KeyboardInterrupt:
            failure = "interrupted"
            node.command(CommandKind.STOP, -1, "interrupted (Ctrl-C at the launcher)")
            _wait_all(node, children, min(grace_s, 3.0))
        finally:
            _stop_all(children)
            node.sleep(0.1)  # reports written just before a child exited
            peers = ([(SIM, 0)] + [(AGENT, i) for i in range(s.n)] + [(RECORDER, 0)]
                     + ([(MEDIUM, 0)] if relayed(s) else []))
            seen = [node.peer_seen_at.get(p) for p in peers]
            ready_s = (max(seen) - t_launch) if all(x is not None for x in seen) else None
            reports = dict(node.reports)
            node.close()
            for ch in children:
                ch.close()
    rec = assemble_record(s, reports, error=failure)
    recorder = reports.get((RECORDER, 0))
    if recorder is not None:
        rec.recorder = recorder.get("recorder")
    else:  # the recorder died: its part files are whole, join them; the capture is not complete
        merge_parts(work / "samples")
        rec.recorder = {"complete_capture": False, "error": "no report from the recorder (it did not finish)"}
    sim = reports.get((SIM, 0), {})
    rec.files = {p.name: p for p in sorted((work / "samples").glob("samples_*.parquet"))}
    if (SIM, 0) not in reports:  # the simulator was killed: its trajectory is in the recorder's samples
        recover_trajectory(rec, rec.files)
    rec.faults = faults_section(s, reports, events, rec.recorder)
    rec.dds = {
        "domain_id": lease.domain_id,
        "run_id": run_id,
        "network": s.network.name,
        "pacing": s.pacing,
        "launch_to_ready_s": ready_s,
        "total_wall_time_s": clock() - t0,
        "started_unix": started_unix,  # when the run held the host (a sweep runs one dds run at a time)
        "ended_unix": time.time(),
        "exit_codes": {ch.name: ch.poll() for ch in children},
        "input_misses": sim.get("input_misses"),
        "late_inputs": sim.get("late_inputs"),
        "pose_resends": sim.get("pose_resends"),
        "relayed": relayed(s),
    }
    rec.files["logs"] = work / "logs"
    rec.scratch = work
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)
    return rec


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


#: children whose end does not end the run: observers (the formation goes on without a recorder)
OBSERVERS = ("recorder",)


def _expendable(s: Scenario) -> set[str]:
    """Children (and their nodes) whose end does not stop the run: observers, and the agents when a lost
    robot carries on (``faults.on_lost_robot``)."""
    names = set(OBSERVERS) | {node_name(RECORDER, 0)}
    if s.faults.on_lost_robot == "carry_on":
        names |= {node_name(AGENT, i) for i in range(s.n)}
    return names


def _supervise(run: LaunchedRun, s: Scenario, progress: Optional[Progress], timeout_s: float, grace_s: float,
               monitor: Optional[Monitor], events: list[dict]) -> Optional[str]:
    """Watch the children until all exited; returns the failure (None if the run went through).

    A control process that exits with an error, or announces FAILED, stops the run; an expendable one
    (:func:`_expendable`) does not: its exit is a fault event in ``events``."""
    node, children = run.node, run.children
    expendable = _expendable(s)
    failure: Optional[str] = None
    stop_deadline: Optional[float] = None
    shown = -1
    ended: set[str] = set()
    while True:
        node.sleep(0.05)
        if progress is not None and node.progress_k > shown:
            shown = node.progress_k
            progress(shown)
        if monitor is not None and failure is None:
            monitor(run)
        codes = {ch.name: ch.poll() for ch in children}
        if all(c is not None for c in codes.values()):
            return failure
        now = clock()
        for name in [n for n, c in codes.items() if c not in (None, 0) and n not in ended]:
            ended.add(name)
            if failure is None and stop_deadline is None:
                events.append({"event": "exited", "process": name, "code": codes[name], "k": node.progress_k,
                               "wall_s": now - run.t_launch})
        if failure is None:
            bad = [ch for ch in children if codes[ch.name] not in (None, 0)
                   and ch.name.split("#")[0] not in expendable]
            failed_peers = [f"{node_name(r, i)}: {rd.detail}" for (r, i), rd in node.peer_states.items()
                            if rd.state == ReadyState.FAILED and node_name(r, i) not in expendable]
            if bad:
                ch = bad[0]
                failure = f"{ch.name} exited with code {codes[ch.name]}: {ch.tail()}"
            elif failed_peers:
                failure = f"failed: {failed_peers[0]}"
            elif now - run.t_launch > timeout_s:
                failure = f"the run did not end within {timeout_s:g} s"
            if failure is not None:
                node.command(CommandKind.STOP, -1, failure)
                stop_deadline = now + grace_s
        elif stop_deadline is not None and now > stop_deadline:
            return failure


def _wait_all(node: LauncherNode, children: list[_Child], seconds: float) -> None:
    end = clock() + seconds
    while clock() < end and any(ch.poll() is None for ch in children):
        node.sleep(0.05)


def _stop_all(children: list[_Child]) -> None:
    """SIGTERM whoever is still running, then SIGKILL after 2 s; reap everyone."""
    alive = [ch for ch in children if ch.poll() is None]
    for ch in alive:
        ch.signal(signal.SIGTERM)
    end = time.monotonic() + 2.0
    for ch in alive:
        try:
            ch.proc.wait(max(0.01, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            ch.signal(signal.SIGKILL)
            ch.proc.wait(5.0)
