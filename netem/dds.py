"""The DDS transport: one participant per process, the netem layer on its receiving side.

Every process of a run (simulator, agents, recorder, launcher) owns one
:class:`Node`: a Cyclone participant configured in code (:mod:`netem.ddsconfig`),
publishing and subscribing in the run's partition, with the control topics
(ready / control / report) every process needs. The role classes add the data
endpoints: :class:`AgentTransport` (a :class:`agents.policies.CandidateSource`
and the agent process's link), :class:`SimTransport`, :class:`RecorderTap` and
:class:`LauncherNode`.

Receiving side. Data samples are taken raw from DDS (their serialized size is
the payload the link model charges), passed through this node's
:class:`netem.links.NodeEmulator` (delay, loss, bandwidth, shared medium: a loss
hits this receiver only) and held in a :class:`netem.delivery.DeliveryQueue`
until their delivery time. Delays count from the sample's DDS source timestamp,
so the real loopback latency is part of the emulated one, not added to it.

Start-up handshake (:meth:`Node.wait_matched`, :meth:`Node.announce`,
:meth:`Node.wait_ready`): each process waits until each of its endpoints has
matched the peers it needs (its writers the readers, its readers the writers),
then announces READY on the transient-local ready topic; the simulator waits
for every agent's and recorder's READY before it publishes step 0. Every wait is
bounded and a timeout names what is missing.

Stop: a STOP command (simulator at the end, launcher on failure or Ctrl-C) seen
during any wait of an agent or the simulator raises :class:`RunStopped`; so does
a peer announcing FAILED.
"""

from __future__ import annotations

import json
import os
import socket
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Optional

from cyclonedds.core import DDSException, InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter, Publisher
from cyclonedds.sub import DataReader, Subscriber
from cyclonedds.topic import Topic

from dmpc.errors import RunError
from netem.dds_types import DATA_QOS, DATA_READER_QOS, LATCHED_QOS, RECORDER_QOS, TOPICS, from_idl, to_idl
from netem.ddsconfig import DdsNetwork, check_domain_id
from netem.delivery import DeliveryQueue
from netem.links import NodeEmulator
from netem.messages import TOPICS as PLAIN
from netem.messages import Candidate, Command, CommandKind, Input, Pose, Ready, ReadyState, Report
from netem.settings import NetworkProfile
from netem.wire import decode, encode, payload_size

try:  # raw samples: (bytes, info) in, bytes out -- the payload size for free, our fast CDR path
    from cyclonedds._clayer import ddspy_take as _ddspy_take
    from cyclonedds._clayer import ddspy_write as _ddspy_write
except ImportError:  # pragma: no cover - other cyclonedds builds
    _ddspy_take = _ddspy_write = None

_ANY = SampleState.Any | ViewState.Any | InstanceState.Any
#: a timed wait shorter than this spins instead of blocking: the kernel timer overshoots a
#: blocking wait by ~0.2-0.3 ms here, which a precise emulated delay cannot afford
SPIN_S = 0.0005
SIM, AGENT, RECORDER, LAUNCHER = "sim", "agent", "recorder", "launcher"


def clock() -> float:
    """The transport's time base: monotonic seconds."""
    return time.monotonic()


class DdsError(RunError):
    """Setting up or using DDS failed; the message names the process and the cause."""


class HandshakeTimeout(DdsError, TimeoutError):
    """A process did not see the peers it needs within the start-up bound."""


class RunStopped(RunError):
    """The run was stopped (STOP command or a failed peer) while this process waited."""

    def __init__(self, reason: str, source: str):
        super().__init__(f"stopped by {source}: {reason}")
        self.reason, self.source = reason, source


# One Cyclone domain object per domain id and process: a second Domain(id) in the same
# process fails, and participants of one process share the domain's configuration.
_DOMAINS: dict[int, list] = {}


def _acquire_domain(domain_id: int, xml: str) -> Domain:
    entry = _DOMAINS.get(domain_id)
    if entry is None:
        entry = _DOMAINS[domain_id] = [Domain(domain_id, xml), 0, xml]
    elif entry[2] != xml:
        raise DdsError(f"domain {domain_id} is already configured differently in this process")
    entry[1] += 1
    return entry[0]


def _release_domain(domain_id: int) -> None:
    entry = _DOMAINS.get(domain_id)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] <= 0:
        del _DOMAINS[domain_id]
        try:
            entry[0].__del__()
        except DDSException:  # pragma: no cover
            pass


def node_name(role: str, ident: int) -> str:
    """Name of a node in link seeds and the topology: ``sim``, ``agent3``, ``recorder0``."""
    return SIM if role == SIM else f"{role}{ident}"


def run_partition(run_id: str) -> str:
    return f"dmpc-{run_id}" if run_id else "dmpc"


@dataclass(frozen=True)
class Roster:
    """Who takes part in a run: N agents, one simulator, ``recorders`` recorders."""

    agents: int
    recorders: int = 1

    def topology(self, topic: str, src: str) -> list[str]:
        """Receivers (emulated network nodes) of a sample of ``topic`` sent by ``src``."""
        agents = [f"agent{i}" for i in range(self.agents)]
        if topic == "candidate":
            return [a for a in agents if a != src]
        if topic == "pose":
            return agents
        if topic == "input":
            return [SIM]
        return []


def take_raw(reader: DataReader, kind: type, n: int = 256) -> list[tuple[Any, Any, int]]:
    """Valid data samples as (plain message of ``kind``, sample info, serialized size);
    instance-state notices skipped."""
    if _ddspy_take is None:  # pragma: no cover
        return [(m, s.sample_info, payload_size(m)) for s in reader.take(n) if s.sample_info.valid_data
                for m in (from_idl(s),)]
    ret = _ddspy_take(reader._ref, _ANY, n)
    if isinstance(ret, int):
        raise DDSException(ret, f"taking samples of {reader.topic.name}")
    return [(decode(kind, data), info, len(data)) for data, info in ret if info.valid_data]


def take_control(reader: DataReader, n: int = 64) -> list[Any]:
    """Valid control samples (ready, command, report) as plain messages."""
    return [from_idl(s) for s in reader.take(n) if s.sample_info.valid_data]


# -- one process's participant --------------------------------------------------------------------
class Node:
    """A process's DDS participant of one run, with the control topics."""

    #: agents and the simulator abort their waits on STOP; observers keep going
    raise_on_stop = True

    def __init__(self, role: str, ident: int, roster: Roster, *, domain_id: int, run_id: str = "",
                 network: Optional[DdsNetwork] = None):
        self.role, self.ident, self.roster = role, int(ident), roster
        self.name = node_name(role, ident)
        self.run_id = run_id
        network = network or DdsNetwork.loopback(roster.agents + 2 + roster.recorders + 4)
        self.network = network
        self.domain_id = check_domain_id(domain_id)
        try:
            _acquire_domain(self.domain_id, network.xml())
            self._has_domain = True
            self.dp = DomainParticipant(domain_id)
        except DDSException as err:
            if getattr(self, "_has_domain", False):
                self._has_domain = False
                _release_domain(self.domain_id)
            raise DdsError(f"{self.name}: cannot create a DDS participant in domain {domain_id} "
                           f"on interface {network.interface!r}: {err}") from None
        part = Qos(Policy.Partition([run_partition(run_id)]))
        self.pub = Publisher(self.dp, part)
        self.sub = Subscriber(self.dp, part)
        self.ws = WaitSet(self.dp)
        self._topics: dict[str, Topic] = {}
        self._writers: dict[str, DataWriter] = {}
        self._conds: list[ReadCondition] = []
        self._pumps: list[Callable[[], None]] = []
        self._expect: list[tuple[str, Any, int]] = []  # (description, entity, count)
        self.seq: dict[str, int] = {}
        # clock mapping: source timestamps (wall ns) -> this process's monotonic seconds
        self._mono_minus_wall_ns = time.monotonic_ns() - time.time_ns()
        self.stop: Optional[Command] = None
        self.progress_k = -1
        self.peer_states: dict[tuple[str, int], Ready] = {}
        self.peer_seen_at: dict[tuple[str, int], float] = {}
        self.reports: dict[tuple[str, int], dict] = {}
        self._control_r = self.reader("control", LATCHED_QOS)
        self._ready_r = self.reader("ready", LATCHED_QOS)
        self._report_r: Optional[DataReader] = None
        self.writer("ready", LATCHED_QOS)
        self.writer("report", LATCHED_QOS)

    # -- entities ---------------------------------------------------------------------------------
    def topic(self, name: str) -> Topic:
        t = self._topics.get(name)
        if t is None:
            tname, dtype = TOPICS[name]
            t = self._topics[name] = Topic(self.dp, tname, dtype)
        return t

    def writer(self, name: str, qos: Qos) -> DataWriter:
        w = self._writers.get(name)
        if w is None:
            w = self._writers[name] = DataWriter(self.pub, self.topic(name), qos)
            self.seq[name] = 0
        return w

    def reader(self, name: str, qos: Qos) -> DataReader:
        r = DataReader(self.sub, self.topic(name), qos)
        cond = ReadCondition(r, _ANY)
        self.ws.attach(cond)
        self._conds.append(cond)
        return r

    def collect_reports(self) -> None:
        """Also keep every process's final report (launcher, recorder)."""
        if self._report_r is None:
            self._report_r = self.reader("report", LATCHED_QOS)

    def expect(self, description: str, entity: Any, count: int) -> None:
        """Handshake condition: ``entity`` (writer or reader) must match ``count`` peers."""
        if count > 0:
            self._expect.append((description, entity, count))

    def publish(self, topic: str, msg: Any) -> int:
        """Write a data sample (stamping its ``seq``); returns its serialized size."""
        msg.seq = self.seq[topic] & 0xFFFFFFFF
        self.seq[topic] += 1
        w = self._writers[topic]
        data = encode(msg) if _ddspy_write is not None and not w._use_version_2 else None
        if data is None:
            w.write(to_idl(msg))
            return payload_size(msg)
        ret = _ddspy_write(w._ref, data)  # what DataWriter.write does after serializing
        if ret < 0:
            raise DDSException(ret, f"{self.name}: writing a {topic} sample")
        return len(data)

    def to_local(self, source_ns: int) -> float:
        return (source_ns + self._mono_minus_wall_ns) * 1e-9

    # -- the event loop ---------------------------------------------------------------------------
    def add_pump(self, fn: Callable[[], None]) -> None:
        self._pumps.append(fn)

    def pump(self) -> None:
        """Take everything that arrived on every reader of this node."""
        for fn in self._pumps:
            fn()
        for cmd in take_control(self._control_r):
            if self.run_id and cmd.run != self.run_id:
                continue
            if cmd.kind == CommandKind.STOP and self.stop is None:
                self.stop = cmd
            elif cmd.kind == CommandKind.PROGRESS:
                self.progress_k = max(self.progress_k, cmd.k)
        for rd in take_control(self._ready_r):
            if not self.run_id or rd.run == self.run_id:
                self.peer_states[(rd.role, rd.id)] = rd
                self.peer_seen_at.setdefault((rd.role, rd.id), clock())
        if self._report_r is not None:
            for rp in take_control(self._report_r):
                if not self.run_id or rp.run == self.run_id:
                    self.reports[(rp.role, rp.id)] = json.loads(rp.json)

    def check(self) -> None:
        """Raise :class:`RunStopped` if the run was stopped or a peer failed."""
        if not self.raise_on_stop:
            return
        if self.stop is not None:
            raise RunStopped(self.stop.reason, self.stop.source)
        for (role, ident), rd in self.peer_states.items():
            if rd.state == ReadyState.FAILED and (role, ident) != (self.role, self.ident):
                raise RunStopped(f"{node_name(role, ident)} failed: {rd.detail}", node_name(role, ident))

    def wait(self, timeout_s: float) -> None:
        """Block until data arrives on any reader or ``timeout_s`` passes."""
        if timeout_s > 0.0:
            self.ws.wait(int(timeout_s * 1e9))

    def sleep(self, timeout_s: float) -> None:
        """Pass ``timeout_s`` while pumping (the event loop's idle)."""
        self._pump_for(timeout_s, self.wait)

    def idle(self, timeout_s: float, every_s: float = 0.02) -> None:
        """Pass ``timeout_s``, pumping every ``every_s`` (not on every sample: an observer that
        wakes for each sample takes a share of the two cores from the control loop)."""
        self._pump_for(timeout_s, lambda left: time.sleep(min(every_s, left)))

    def _pump_for(self, timeout_s: float, pause: Callable[[float], None]) -> None:
        """Pump, then ``pause(seconds left)``, until ``timeout_s`` has passed."""
        end = clock() + timeout_s
        while True:
            self.pump()
            left = end - clock()
            if left <= 0.0:
                return
            pause(left)

    def poll_queue(self, queue: DeliveryQueue, timeout_s: float) -> list:
        """Items of ``queue`` due now; if none, wait at most ``timeout_s`` for some."""
        now = clock()
        end = now + max(0.0, timeout_s)
        while True:
            self.pump()
            self.check()
            now = clock()
            due = queue.pop_due(now)
            if due or now >= end:
                return due
            nxt = queue.next_time()
            left = (end if nxt is None else min(end, nxt)) - now
            if left > SPIN_S:
                self.wait(left - SPIN_S)

    # -- handshake --------------------------------------------------------------------------------
    def wait_matched(self, timeout_s: float) -> float:
        """Wait until every endpoint matched its expected peers; returns the seconds it took."""
        t0 = clock()
        while True:
            missing = []
            for desc, ent, count in self._expect:
                st = (ent.get_publication_matched_status() if isinstance(ent, DataWriter)
                      else ent.get_subscription_matched_status())
                if st.current_count < count:
                    missing.append(f"{desc} matched {st.current_count} of {count}")
            if not missing:
                return clock() - t0
            if clock() - t0 >= timeout_s:
                raise HandshakeTimeout(
                    f"{self.name}: peers missing after {timeout_s:g} s (domain {self.domain_id}, "
                    f"interface {self.network.interface}): " + "; ".join(missing))
            self.pump()
            self._check_startup()
            self.wait(0.005)

    def announce(self, state: ReadyState, detail: str = "") -> None:
        self._writers["ready"].write(to_idl(Ready(
            role=self.role, id=self.ident, run=self.run_id, state=int(state), pid=os.getpid(),
            host=socket.gethostname(), detail=detail[:2000])))

    def _check_startup(self) -> None:
        """A STOP during start-up ends start-up for every role (observers included)."""
        if self.stop is not None:
            raise RunStopped(self.stop.reason, self.stop.source)

    def wait_ready(self, peers: Iterable[tuple[str, int]], timeout_s: float) -> float:
        """Wait for READY of every (role, id) in ``peers``; returns the seconds it took."""
        peers = list(peers)
        t0 = clock()
        while True:
            self.pump()
            self._check_startup()
            failed = [(p, self.peer_states[p]) for p in peers
                      if p in self.peer_states and self.peer_states[p].state == ReadyState.FAILED]
            if failed:
                (role, ident), rd = failed[0]
                raise DdsError(f"{self.name}: {node_name(role, ident)} failed during start-up: {rd.detail}")
            missing = [p for p in peers if p not in self.peer_states]
            if not missing:
                return clock() - t0
            if clock() - t0 >= timeout_s:
                names = ", ".join(node_name(r, i) for r, i in missing)
                raise HandshakeTimeout(f"{self.name}: no READY from {names} within {timeout_s:g} s")
            self.wait(min(0.05, timeout_s))

    # -- control ----------------------------------------------------------------------------------
    def command(self, kind: CommandKind, k: int = -1, reason: str = "") -> None:
        self.writer("control", LATCHED_QOS).write(to_idl(
            Command(source=self.name, run=self.run_id, kind=int(kind), k=int(k), reason=reason[:2000])))

    def report(self, data: dict) -> None:
        """Publish this process's final statistics (JSON) for the launcher / recorder."""
        self._writers["report"].write(to_idl(Report(role=self.role, id=self.ident, run=self.run_id,
                                                    json=json.dumps(data))))

    def wait_stop(self, timeout_s: float) -> Optional[Command]:
        """Wait (bounded) for the STOP command; returns it, or None on timeout."""
        end = clock() + timeout_s
        while self.stop is None and clock() < end:
            self.pump()
            if self.stop is None:
                self.wait(min(0.05, end - clock()))
        return self.stop

    def sign_off(self, error: Optional[str], timeout_s: float = 5.0) -> bool:
        """Announce DONE (or FAILED with ``error``), then :meth:`flush`: the last words of a process."""
        self.announce(ReadyState.FAILED if error else ReadyState.DONE, error or "")
        return self.flush(timeout_s)

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait (bounded) until every reliable reader acknowledged what this node wrote."""
        ok = True
        end = clock() + timeout_s
        for w in self._writers.values():
            try:
                ok = w.wait_for_acks(int(max(0.0, end - clock()) * 1e9)) and ok
            except DDSException:
                ok = False
        return ok

    def close(self) -> None:
        """Delete the participant (and every entity of it) and the domain."""
        dp = getattr(self, "dp", None)
        if dp is not None:
            try:
                dp.__del__()
            except DDSException:  # pragma: no cover - already gone
                pass
            self.dp = None
        if getattr(self, "_has_domain", False):
            self._has_domain = False
            _release_domain(self.domain_id)
        self._writers.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _DataIn:
    """A data reader feeding this node's emulated links and its delivery queue."""

    def __init__(self, node: Node, topic: str, qos: Qos, sender_of: Callable[[Any], int],
                 emulator: Optional[NodeEmulator], deliver: bool = True,
                 name_of: Callable[[int], str] = lambda i: f"agent{i}"):
        """``sender_of(msg)`` is the sending robot's index (or 0 for the simulator), ``name_of``
        turns it into the node name of the link models."""
        self.node, self.topic, self.sender_of, self.name_of = node, topic, sender_of, name_of
        self._names: dict[int, str] = {}
        self.em, self.deliver = emulator, deliver
        self.arrival_timebase = emulator is not None and emulator.profile.timebase == "arrival"
        self.reader = node.reader(topic, qos)
        self.kind = PLAIN[topic]
        self.queue: DeliveryQueue = DeliveryQueue()
        self.received = 0
        self.delivered = 0
        self.latency_sum_s = 0.0  # delivery (≥ real arrival) - send, of the delivered samples
        node.add_pump(self.ingest)

    def ingest(self) -> None:
        got = take_raw(self.reader, self.kind)
        if not got:
            return
        t_arr = clock()
        em, topic, push = self.em, self.topic, self.queue.push
        offset = self.node._mono_minus_wall_ns
        for msg, info, size in got:
            t_send = (info.source_timestamp + offset) * 1e-9
            if t_send > t_arr or self.arrival_timebase:
                t_send = t_arr
            if em is None:
                push(t_arr, t_send, msg)
                continue
            src = self._names.get(self.sender_of(msg))
            if src is None:
                src = self._names[self.sender_of(msg)] = self.name_of(self.sender_of(msg))
            if not self.deliver:
                em.overhear(topic, src, t_send, size)
                continue
            self.received += 1
            t = em.receive(topic, src, t_send, size)
            if t is not None:
                if t < t_arr:
                    t = t_arr
                self.delivered += 1
                self.latency_sum_s += t - t_send
                push(t, t_send, msg)

    def poll(self, timeout_s: float) -> list:
        return self.node.poll_queue(self.queue, timeout_s)


def _netem_stats(emulator: Optional[NodeEmulator], inputs: list[_DataIn]) -> dict:
    """The emulator's per-topic link totals plus the observed latency (real arrival included)."""
    if emulator is None:
        return {}
    out = emulator.stats()
    for d in inputs:
        if d.deliver and d.topic in out and d.delivered:
            out[d.topic]["observed_latency_ms"] = 1e3 * d.latency_sum_s / d.delivered
    return out


def _emulator(profile: Optional[NetworkProfile], seed: int, me: str, roster: Roster) -> Optional[NodeEmulator]:
    return None if profile is None else NodeEmulator(profile, seed, me, topology=roster.topology)


# -- roles ------------------------------------------------------------------------------------------
class AgentTransport(Node):
    """Robot ``robot``'s side: candidates in/out (a CandidateSource), poses in, inputs out."""

    def __init__(self, robot: int, roster: Roster, *, profile: Optional[NetworkProfile] = None,
                 seed: int = 0, domain_id: int, run_id: str = "", network: Optional[DdsNetwork] = None):
        super().__init__(AGENT, robot, roster, domain_id=domain_id, run_id=run_id, network=network)
        n, r = roster.agents, roster.recorders
        self.emulator = _emulator(profile, seed, self.name, roster)
        cw = self.writer("candidate", DATA_QOS)
        iw = self.writer("input", DATA_QOS)
        self._cand = _DataIn(self, "candidate", DATA_READER_QOS, lambda m: m.sender, self.emulator)
        self._pose = _DataIn(self, "pose", DATA_READER_QOS, lambda m: 0, self.emulator, name_of=lambda i: SIM)
        self.expect("candidate writer -> other agents and recorders", cw, n - 1 + r)
        self.expect("candidate reader <- other agents", self._cand.reader, n - 1)
        self.expect("pose reader <- simulator", self._pose.reader, 1)
        self.expect("input writer -> simulator and recorders", iw, 1 + r)
        self.expect("control reader <- simulator", self._control_r, 1)
        if self.emulator is not None and self.emulator.medium is not None:
            # the shared medium also carries the other agents' inputs to the simulator
            ov = _DataIn(self, "input", DATA_READER_QOS, lambda m: m.robot, self.emulator, deliver=False)
            self.expect("input reader (shared medium) <- other agents", ov.reader, n - 1)

    def now(self) -> float:
        return clock()

    def poll_candidates(self, timeout_s: float) -> list[Candidate]:
        return self._cand.poll(timeout_s)

    def poll_poses(self, timeout_s: float) -> list[Pose]:
        return self._pose.poll(timeout_s)

    def publish_candidate(self, msg: Candidate) -> None:
        size = self.publish("candidate", msg)
        if self.emulator is not None:
            self.emulator.send("candidate", clock(), size)

    def publish_input(self, msg: Input) -> None:
        size = self.publish("input", msg)
        if self.emulator is not None:
            self.emulator.send("input", clock(), size)

    def netem_stats(self) -> dict:
        return _netem_stats(self.emulator, [self._cand, self._pose])


class SimTransport(Node):
    """The simulator's side: poses out, inputs in, START/STOP/PROGRESS out."""

    def __init__(self, roster: Roster, *, profile: Optional[NetworkProfile] = None, seed: int = 0,
                 domain_id: int, run_id: str = "", network: Optional[DdsNetwork] = None):
        super().__init__(SIM, 0, roster, domain_id=domain_id, run_id=run_id, network=network)
        n, r = roster.agents, roster.recorders
        self.emulator = _emulator(profile, seed, SIM, roster)
        pw = self.writer("pose", DATA_QOS)
        cw = self.writer("control", LATCHED_QOS)
        self._inputs = _DataIn(self, "input", DATA_READER_QOS, lambda m: m.robot, self.emulator)
        self.expect("pose writer -> agents and recorders", pw, n + r)
        self.expect("input reader <- agents", self._inputs.reader, n)
        self.expect("control writer -> agents and recorders", cw, n + r)
        if self.emulator is not None and self.emulator.medium is not None:
            ov = _DataIn(self, "candidate", DATA_READER_QOS, lambda m: m.sender, self.emulator, deliver=False)
            self.expect("candidate reader (shared medium) <- agents", ov.reader, n)

    def now(self) -> float:
        return clock()

    def publish_pose(self, msg: Pose) -> None:
        size = self.publish("pose", msg)
        if self.emulator is not None:
            self.emulator.send("pose", clock(), size)

    def poll_inputs(self, timeout_s: float) -> list[Input]:
        return self._inputs.poll(timeout_s)

    def netem_stats(self) -> dict:
        return _netem_stats(self.emulator, [self._inputs])


class RecorderTap(Node):
    """Sees every data sample unimpaired (KeepAll), with its receive and source times."""

    raise_on_stop = False

    def __init__(self, roster: Roster, ident: int = 0, *, domain_id: int, run_id: str = "",
                 network: Optional[DdsNetwork] = None, on_sample: Callable[[str, Any, Any, int, int], None]):
        super().__init__(RECORDER, ident, roster, domain_id=domain_id, run_id=run_id, network=network)
        n = roster.agents
        self.collect_reports()
        self.on_sample = on_sample
        for topic, count in (("pose", 1), ("candidate", n), ("input", n)):
            rd = self.reader(topic, RECORDER_QOS)
            self.expect(f"{topic} reader <- writers", rd, count)
            self.add_pump(lambda rd=rd, topic=topic: self._take(topic, rd))
        self.expect("control reader <- simulator", self._control_r, 1)

    def _take(self, topic: str, reader: DataReader) -> None:
        while True:
            got = take_raw(reader, PLAIN[topic])
            if not got:
                return
            t_ns = time.time_ns()
            for msg, info, size in got:
                self.on_sample(topic, msg, info, size, t_ns)


class LauncherNode(Node):
    """The launcher's view: who is ready, progress, reports; it can STOP the run."""

    raise_on_stop = False

    def __init__(self, roster: Roster, *, domain_id: int, run_id: str, network: Optional[DdsNetwork] = None):
        super().__init__(LAUNCHER, 0, roster, domain_id=domain_id, run_id=run_id, network=network)
        self.collect_reports()
        self.writer("control", LATCHED_QOS)
