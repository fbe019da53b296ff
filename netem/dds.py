"""The DDS transport: one participant per process; data goes direct, or through the medium relay.

Every process of a run (simulator, agents, recorder, launcher, medium relay)
owns one :class:`Node`: a Cyclone participant configured in code
(:mod:`netem.ddsconfig`), in the run's partition, with the control topics
(ready / control / report) every process needs. The role classes add the data
endpoints: :class:`AgentTransport`, :class:`SimTransport`, :class:`RecorderTap`
and :class:`LauncherNode`; the relay is :mod:`netem.relay`. A process runs its
loop (:mod:`netem.io`) with :func:`drive`, which performs each ``Send`` and
``Receive`` on its node.

Data paths. With an ideal network the data topics are published and read in the
run's partition: every sample goes straight to its readers. With an emulated
network (``relayed``) every writer publishes into the run's *tx* partition and
every reader reads only its own *rx* partition; the medium relay between them
(:class:`netem.relay.MediumRelay`) is the one process that holds the network
model (:class:`netem.network.Network`), so all nodes share one picture of the
links and the shared medium, exactly as on the in-process engine. The recorder
reads what was sent (the tx partition, or the run's).

Start-up handshake (:meth:`Node.wait_matched`, :meth:`Node.announce`,
:meth:`Node.wait_ready`): each process waits until each of its endpoints has
matched the peers it needs (its writers the readers, its readers the writers),
then announces READY on the transient-local ready topic; the simulator waits
for every agent's, recorder's (and the relay's) READY before it publishes step
0. Every wait is bounded and a timeout names what is missing.

Stop: a STOP command (simulator at the end, launcher on failure or Ctrl-C) seen
during any wait of an agent or the simulator raises :class:`RunStopped`; so does
a peer announcing FAILED. A loop's ``Receive("control", t)`` returns the STOP
command instead (the agent's linger after its last step).
"""

from __future__ import annotations

import functools
import json
import os
import socket
import time
from typing import Any, Callable, Iterable, Optional

from cyclonedds.core import (
    DDSException,
    Entity,
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter, Publisher
from cyclonedds.sub import DataReader, Subscriber
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from dmpc.errors import RunError
from netem import dds_compat  # noqa: F401 - what the 0.10.2 binding lacks (the secure build)
from netem.dds_types import DATA_QOS, DATA_READER_QOS, LATCHED_QOS, RECORDER_QOS, TOPICS, from_idl, to_idl
from netem.ddsconfig import DdsNetwork, check_domain_id
from netem.io import Loop, Receive
from netem.messages import TOPICS as PLAIN
from netem.messages import Command, CommandKind, Ready, ReadyState, Report
from netem.topology import AGENT, LAUNCHER, RECORDER, SIM, Roster, node_name
from netem.wire import decode, encode, payload_size


class DdsError(RunError):
    """Setting up or using DDS failed; the message names the process and the cause."""


def _probe_private_api() -> tuple[Callable, Callable]:
    """The private cyclonedds API the fast path needs, checked once at import (this module is the only
    user): ``_clayer.ddspy_take``/``ddspy_write`` (raw CDR in and out, :mod:`netem.wire`) and an
    entity's ``_ref`` (its C handle). ``DataWriter._use_version_2`` is optional (absent: XCDR1)."""
    import cyclonedds

    version = getattr(cyclonedds, "__version__", "unknown")
    try:
        from cyclonedds._clayer import ddspy_take, ddspy_write
    except ImportError as err:
        raise DdsError(f"cyclonedds {version}: its private C layer lacks what dmpc needs ({err}); "
                       "install a cyclonedds in the tested range (pyproject.toml)") from None
    if "_ref" not in Entity.__init__.__code__.co_names:
        raise DdsError(f"cyclonedds {version}: entities no longer keep their handle in ._ref; "
                       "install a cyclonedds in the tested range (pyproject.toml)")
    return ddspy_take, ddspy_write


_ddspy_take, _ddspy_write = _probe_private_api()


def _guarded(what: str):
    """Method decorator: a cyclonedds error becomes a :class:`DdsError` naming the node and ``what``."""
    def wrap(fn):
        @functools.wraps(fn)
        def call(self, *args, **kwargs):
            try:
                return fn(self, *args, **kwargs)
            except DDSException as err:
                raise DdsError(f"{getattr(self, 'name', 'dds')}: {what}: {err}") from None
        return call
    return wrap


def _v2(writer: DataWriter) -> bool:
    """Whether ``writer`` writes XCDR2 (then the generic serializer is used, not :mod:`netem.wire`)."""
    return bool(getattr(writer, "_use_version_2", False))


def _wait_for_acks(writer: DataWriter, timeout_s: float) -> bool:
    """Whether every reliable reader acknowledged what ``writer`` wrote within ``timeout_s``."""
    try:
        return bool(writer.wait_for_acks(int(max(0.0, timeout_s) * 1e9)))
    except AttributeError:  # cyclonedds 11.0.1: its timeout branch reads a missing Exception.DDS_RETCODE_TIMEOUT
        return False
    except DDSException:  # the writer or its readers are gone
        return False


_ANY = SampleState.Any | ViewState.Any | InstanceState.Any
#: a watched peer counts as lost this long after its last sign of life. Cyclone's own threads assert the
#: liveliness of its heartbeat writer, so a busy peer stays alive and a killed one (or one whose host went
#: away) is lost; measured on loopback: noticed 0.8 s after a SIGKILL with a 1 s lease. 1.5 s was too short
#: on a loaded host: a secured run beside two CPU hogs and four intruders lost its live simulator after
#: 96 steps (tests/test_security.py); 2.5 s still tells a killed simulator within 5 s (tests/test_faults.py)
ALIVE_LEASE_S = 2.5
#: a process that did not run for a lease watches its peers afresh; each must show itself within this, s
REWATCH_S = 4 * ALIVE_LEASE_S
#: how often a node looks at the liveliness of the peers it watches, s
ALIVE_CHECK_S = 0.1
#: bound on a node's last flush once a peer is lost (its readers still look matched until their lease ends)
LOST_FLUSH_S = 0.5
_ALIVE_QOS = Qos(Policy.Reliability.Reliable(duration(seconds=1)),
                 Policy.Liveliness.Automatic(duration(seconds=ALIVE_LEASE_S)))
#: a timed wait shorter than this spins instead of blocking: the kernel timer overshoots a
#: blocking wait by ~0.2-0.3 ms here, which a precise emulated delay cannot afford
SPIN_S = 0.0005


def clock() -> float:
    """The transport's time base: monotonic seconds."""
    return time.monotonic()


class HandshakeTimeout(DdsError, TimeoutError):
    """A process did not see the peers it needs within the start-up bound."""


class PeerLost(RunError):
    """A peer this process depends on (the simulator) shows no sign of life any more."""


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


def run_partition(run_id: str) -> str:
    return f"dmpc-{run_id}" if run_id else "dmpc"


def tx_partition(run_id: str) -> str:
    """Where every data writer publishes when the network is emulated (the relay reads it)."""
    return run_partition(run_id) + ".tx"


def alive_partition(run_id: str, node: str) -> str:
    """Where node ``node`` keeps its heartbeat writer (a watcher's reader there sees only that node)."""
    return f"{run_partition(run_id)}.alive.{node}"


def rx_partition(run_id: str, node: str) -> str:
    """Where node ``node`` reads its data when the network is emulated (the relay writes it)."""
    return f"{run_partition(run_id)}.rx.{node}"


def take_raw(reader: DataReader, kind: type, n: int = 256) -> list[tuple[Any, Any, int]]:
    """Valid data samples as (plain message of ``kind``, sample info, serialized size);
    instance-state notices skipped."""
    return [(decode(kind, data), info, len(data)) for data, info in _take(reader, n) if info.valid_data]


def take_bytes(reader: DataReader, n: int = 256) -> list[tuple[bytes, Any]]:
    """Valid data samples as (serialized bytes, sample info): what the relay passes on unchanged."""
    return [(data, info) for data, info in _take(reader, n) if info.valid_data]


def _take(reader: DataReader, n: int) -> list:
    """Up to ``n`` samples as (serialized bytes, sample info), through the C layer."""
    ret = _ddspy_take(reader._ref, _ANY, n)
    if isinstance(ret, int):
        raise DdsError(f"taking samples of {reader.topic.name}: {DDSException(ret)}")
    return ret


def _report_of(rp: Report) -> dict:
    """A process's final report; a malformed one (not a JSON object) is kept as what it is, never fatal."""
    try:
        data = json.loads(rp.json)
    except ValueError as err:
        return {"error": f"malformed report from {node_name(rp.role, rp.id)}: {err}"}
    return data if isinstance(data, dict) else {"error": f"malformed report from {node_name(rp.role, rp.id)}"}


def take_control(reader: DataReader, n: int = 64) -> list[Any]:
    """Valid control samples (ready, command, report) as plain messages."""
    try:
        return [from_idl(s) for s in reader.take(n) if s.sample_info.valid_data]
    except DDSException as err:
        raise DdsError(f"taking samples of {reader.topic.name}: {err}") from None


# -- one process's participant --------------------------------------------------------------------
class Node:
    """A process's DDS participant of one run, with the control topics."""

    #: agents and the simulator abort their waits on STOP; observers keep going
    raise_on_stop = True

    def __init__(self, role: str, ident: int, roster: Roster, *, domain_id: int, run_id: str = "",
                 network: Optional[DdsNetwork] = None, relayed: bool = False):
        """``relayed``: the run's network is emulated, data goes through the medium relay."""
        self.role, self.ident, self.roster = role, int(ident), roster
        self.name = node_name(role, ident)
        self.run_id, self.relayed = run_id, relayed
        network = network or DdsNetwork.loopback(roster.agents + 2 + roster.recorders + 4)
        self.network = network
        self.domain_id = check_domain_id(domain_id)
        try:
            _acquire_domain(self.domain_id, network.xml(self.name))
            self._has_domain = True
            self.dp = DomainParticipant(domain_id)
        except DDSException as err:
            if getattr(self, "_has_domain", False):
                self._has_domain = False
                _release_domain(self.domain_id)
            raise DdsError(f"{self.name}: cannot create a DDS participant in domain {domain_id} "
                           f"on interface {network.interface!r}: {err}") from None
        self._pubs: dict[str, Publisher] = {}
        self._subs: dict[str, Subscriber] = {}
        self.pub = self._publisher(run_partition(run_id))
        self.sub = self._subscriber(run_partition(run_id))
        self.ws = self._waitset()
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
        self._watched: dict[tuple[str, int], list] = {}  # peer -> [liveliness reader, seen alive]
        self._next_alive_check = self._next_beat = clock()
        self._beat: Optional[DataWriter] = None  # the heartbeat writer, if watchers may watch this node
        self.lost: Optional[str] = None  # why a watched peer counts as lost
        self._control_r = self.reader("control", LATCHED_QOS)
        self._ready_r = self.reader("ready", LATCHED_QOS)
        self._report_r: Optional[DataReader] = None
        self.writer("ready", LATCHED_QOS)
        self.writer("report", LATCHED_QOS)

    # -- entities ---------------------------------------------------------------------------------
    @_guarded("creating a wait set")
    def _waitset(self) -> WaitSet:
        return WaitSet(self.dp)

    @_guarded("creating a topic")
    def topic(self, name: str) -> Topic:
        t = self._topics.get(name)
        if t is None:
            tname, dtype = TOPICS[name]
            t = self._topics[name] = Topic(self.dp, tname, dtype)
        return t

    @_guarded("creating a publisher")
    def _publisher(self, partition: str) -> Publisher:
        pub = self._pubs.get(partition)
        if pub is None:
            pub = self._pubs[partition] = Publisher(self.dp, Qos(Policy.Partition([partition])))
        return pub

    @_guarded("creating a subscriber")
    def _subscriber(self, partition: str) -> Subscriber:
        sub = self._subs.get(partition)
        if sub is None:
            sub = self._subs[partition] = Subscriber(self.dp, Qos(Policy.Partition([partition])))
        return sub

    @_guarded("creating a writer")
    def writer(self, name: str, qos: Qos, partition: Optional[str] = None, key: Optional[str] = None) -> DataWriter:
        """The writer of topic ``name`` (in ``partition``, default the run's), one per ``key``."""
        key = key or name
        w = self._writers.get(key)
        if w is None:
            pub = self.pub if partition is None else self._publisher(partition)
            w = self._writers[key] = DataWriter(pub, self.topic(name), qos)
            self.seq[key] = 0
        return w

    @_guarded("creating a reader")
    def reader(self, name: str, qos: Qos, partition: Optional[str] = None) -> DataReader:
        """A reader of topic ``name`` in ``partition`` (default the run's), woken in this node's wait set."""
        sub = self.sub if partition is None else self._subscriber(partition)
        r = DataReader(sub, self.topic(name), qos)
        cond = ReadCondition(r, _ANY)
        self.ws.attach(cond)
        self._conds.append(cond)
        return r

    def data_writer(self, topic: str) -> DataWriter:
        """The writer of a data topic: into the relay's tx partition when relayed."""
        return self.writer(topic, DATA_QOS, tx_partition(self.run_id) if self.relayed else None)

    def data_reader(self, topic: str, qos: Qos = DATA_READER_QOS) -> DataReader:
        """A reader of a data topic: this node's rx partition when relayed."""
        return self.reader(topic, qos, rx_partition(self.run_id, self.name) if self.relayed else None)

    def heartbeat(self) -> None:
        """Let watchers see this node alive (:meth:`watch`): a writer whose liveliness DDS asserts, and
        :meth:`pump` writes to every third of a lease (Cyclone revives a lapsed writer only on a write)."""
        self._beat = self.writer("ready", _ALIVE_QOS, alive_partition(self.run_id, self.name), key="alive")

    @_guarded("writing its heartbeat")
    def _heartbeat(self) -> None:
        now = clock()
        if self._beat is not None and now >= self._next_beat:
            self._next_beat = now + ALIVE_LEASE_S / 3
            self._beat.write(to_idl(Ready(role=self.role, id=self.ident, run=self.run_id,
                                          state=int(ReadyState.READY), pid=os.getpid(), host="", detail="")))

    @_guarded("watching a peer")
    def watch(self, role: str, ident: int) -> None:
        """Notice when peer (role, ident) dies (its :meth:`heartbeat` lapses): :attr:`lost` says so and
        :meth:`check` raises :class:`PeerLost`. A peer not seen alive yet is not lost."""
        old = self._watched.get((role, ident))
        if old is not None:
            old[0].__del__()
        sub = self._subscriber(alive_partition(self.run_id, node_name(role, ident)))
        # [reader, seen alive, watched afresh until]: a peer seen before must show itself again by then
        seen = old is not None and old[1]
        self._watched[(role, ident)] = [DataReader(sub, self.topic("ready"), _ALIVE_QOS), seen,
                                        clock() + REWATCH_S if seen else 0.0]

    def _check_alive(self) -> None:
        now = clock()
        if self.lost is not None or not self._watched or now < self._next_alive_check:
            return
        if now - self._next_alive_check > ALIVE_LEASE_S:
            # this process did not run for a lease (SIGSTOP, starved): its readers saw every peer's lease
            # lapse, and Cyclone does not revive a writer that only asserts liveliness; watch afresh
            for peer in list(self._watched):
                self.watch(*peer)
        self._next_alive_check = now + ALIVE_CHECK_S
        for (role, ident), entry in self._watched.items():
            try:
                alive = entry[0].get_liveliness_changed_status().alive_count > 0
                known = entry[0].get_subscription_matched_status().current_count > 0
            except DDSException as err:
                raise DdsError(f"{self.name}: watching {node_name(role, ident)}: {err}") from None
            if alive:
                entry[1], entry[2] = True, 0.0
            elif entry[1] and (now > entry[2] if entry[2] else known):  # matched but silent: dead
                self.lost = (f"{node_name(role, ident)} lost: no sign of life for {ALIVE_LEASE_S:g} s "
                             "(killed, or its host is unreachable)")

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
        if _v2(w):
            w.write(to_idl(msg))
            return payload_size(msg)
        data = encode(msg)
        ret = _ddspy_write(w._ref, data)  # what DataWriter.write does after serializing
        if ret < 0:
            raise DdsError(f"{self.name}: writing a {topic} sample: {DDSException(ret)}")
        return len(data)

    def write_bytes(self, writer: DataWriter, data: bytes, topic: str) -> None:
        """Write a sample given as its serialized bytes (the relay's pass-through)."""
        if _v2(writer):  # pragma: no cover - an XCDR2 writer: the generic path
            writer.write(TOPICS[topic][1].deserialize(data))
            return
        ret = _ddspy_write(writer._ref, data)
        if ret < 0:
            raise DdsError(f"{self.name}: relaying a {topic} sample: {DDSException(ret)}")

    def to_local(self, source_ns: int) -> float:
        return (source_ns + self._mono_minus_wall_ns) * 1e-9

    # -- the event loop ---------------------------------------------------------------------------
    def add_pump(self, fn: Callable[[], None]) -> None:
        self._pumps.append(fn)

    def pump(self) -> None:
        """Take everything that arrived on every reader of this node."""
        for fn in self._pumps:
            fn()
        self._check_alive()
        self._heartbeat()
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
                    self.reports[(rp.role, rp.id)] = _report_of(rp)

    def check(self) -> None:
        """Raise :class:`PeerLost` if a watched peer died, :class:`RunStopped` if the run was stopped
        or a peer failed."""
        if self.lost is not None:
            raise PeerLost(f"{self.name}: {self.lost}")
        if not self.raise_on_stop:
            return
        if self.stop is not None:
            raise RunStopped(self.stop.reason, self.stop.source)
        for (role, ident), rd in self.peer_states.items():
            if rd.state == ReadyState.FAILED and (role, ident) != (self.role, self.ident):
                raise RunStopped(f"{node_name(role, ident)} failed: {rd.detail}", node_name(role, ident))

    @_guarded("waiting for data")
    def wait(self, timeout_s: float) -> None:
        """Block until data arrives on any reader or ``timeout_s`` passes (a node that watches a peer
        wakes every :data:`ALIVE_CHECK_S`: a dead peer sends nothing that would wake it)."""
        if self._watched or self._beat is not None:
            timeout_s = min(timeout_s, ALIVE_CHECK_S)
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

    def poll_queue(self, queue: list, timeout_s: float) -> list:
        """Everything in ``queue`` (emptied); if nothing is there, wait at most ``timeout_s`` for some."""
        end = clock() + max(0.0, timeout_s)
        while True:
            self.pump()
            self.check()
            if queue:
                out = queue[:]
                queue.clear()
                return out
            left = end - clock()
            if left <= 0.0:
                return []
            if left > SPIN_S:
                self.wait(left - SPIN_S)

    # -- handshake --------------------------------------------------------------------------------
    @_guarded("matching peers")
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

    @_guarded("announcing its state")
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
    @_guarded("sending a command")
    def command(self, kind: CommandKind, k: int = -1, reason: str = "") -> None:
        self.writer("control", LATCHED_QOS).write(to_idl(
            Command(source=self.name, run=self.run_id, kind=int(kind), k=int(k), reason=reason[:2000])))

    @_guarded("sending its report")
    def report(self, data: dict) -> None:
        """Publish this process's final statistics (JSON) for the launcher / recorder."""
        self._writers["report"].write(to_idl(Report(role=self.role, id=self.ident, run=self.run_id,
                                                    json=json.dumps(data))))

    def wait_stop(self, timeout_s: float) -> Optional[Command]:
        """Wait (bounded) for the STOP command; returns it, or None on timeout."""
        end = clock() + timeout_s
        while self.stop is None and clock() < end:
            self.pump()
            if self.lost is not None:
                raise PeerLost(f"{self.name}: {self.lost}")
            if self.stop is None:
                self.wait(min(0.05, end - clock()))
        return self.stop

    def sign_off(self, error: Optional[str], timeout_s: float = 5.0) -> bool:
        """Announce DONE (or FAILED with ``error``), then :meth:`flush`: the last words of a process
        (bounded by :data:`LOST_FLUSH_S` once a peer is lost: its readers will never acknowledge)."""
        self.announce(ReadyState.FAILED if error else ReadyState.DONE, error or "")
        return self.flush(min(timeout_s, LOST_FLUSH_S) if self.lost else timeout_s)

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait (bounded) until every reliable reader acknowledged what this node wrote."""
        ok = True
        end = clock() + timeout_s
        for w in self._writers.values():
            ok = _wait_for_acks(w, end - clock()) and ok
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
    """A data reader feeding this node's queue of one topic (what ``Receive(topic)`` takes)."""

    def __init__(self, node: Node, topic: str, qos: Qos = DATA_READER_QOS):
        self.node, self.topic, self.kind = node, topic, PLAIN[topic]
        self.reader = node.data_reader(topic, qos)
        self.queue: list = []
        self.received = 0
        node.add_pump(self.ingest)

    def ingest(self) -> None:
        got = take_raw(self.reader, self.kind)
        if not got:
            return
        self.received += len(got)
        # samples of one take are grouped by key, not in arrival order: restore the send order
        got.sort(key=lambda g: g[1].source_timestamp)
        self.queue.extend(msg for msg, _, _ in got)

    def poll(self, timeout_s: float) -> list:
        return self.node.poll_queue(self.queue, timeout_s)


class DataNode(Node):
    """A node that runs a loop (:mod:`netem.io`): ``send`` and ``receive`` by topic name."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.inputs: dict[str, _DataIn] = {}

    def receive(self, topic: str, timeout_s: float) -> list:
        """``Receive(topic, timeout_s)``: the samples that arrived; for ``control``, the STOP command."""
        if topic == "control":
            stop = self.wait_stop(timeout_s)
            return [stop] if stop is not None else []
        return self.inputs[topic].poll(timeout_s)

    def send(self, topic: str, msg: Any) -> None:
        self.publish(topic, msg)

    def now(self) -> float:
        return clock()


def drive(loop: Loop, node: DataNode) -> Any:
    """Run ``loop`` on ``node``: each Send published, each Receive waited for on the wall clock.

    Whatever the node raises (a stopped run, Ctrl-C) closes the loop first, so its own
    ``finally`` blocks run, then propagates. Returns what the loop returns.
    """
    resp = None
    while True:
        try:
            req = loop.send(resp)
        except StopIteration as done:
            return done.value
        try:
            if type(req) is Receive:
                resp = node.receive(req.topic, req.timeout_s)
            else:
                node.send(req.topic, req.msg)
                resp = None
        except BaseException:
            loop.close()
            raise


# -- roles ------------------------------------------------------------------------------------------
class AgentTransport(DataNode):
    """Robot ``robot``'s side: candidates in and out, poses in, inputs out."""

    def __init__(self, robot: int, roster: Roster, *, domain_id: int, run_id: str = "",
                 network: Optional[DdsNetwork] = None, relayed: bool = False):
        super().__init__(AGENT, robot, roster, domain_id=domain_id, run_id=run_id, network=network,
                         relayed=relayed)
        n, r = roster.agents, roster.recorders
        cw = self.data_writer("candidate")
        iw = self.data_writer("input")
        self.inputs = {"candidate": _DataIn(self, "candidate"), "pose": _DataIn(self, "pose")}
        relay = 1 if relayed else 0
        self.expect("candidate writer -> " + ("relay and recorders" if relayed else "other agents and recorders"),
                    cw, (relay if relayed else n - 1) + r)
        self.expect("candidate reader <- " + ("relay" if relayed else "other agents"),
                    self.inputs["candidate"].reader, relay if relayed else n - 1)
        self.expect("pose reader <- " + ("relay" if relayed else "simulator"), self.inputs["pose"].reader, 1)
        self.expect("input writer -> " + ("relay and recorders" if relayed else "simulator and recorders"),
                    iw, 1 + r)
        self.expect("control reader <- simulator", self._control_r, 1)
        self.watch(SIM, 0)


class SimTransport(DataNode):
    """The simulator's side: poses out, inputs in, START/STOP/PROGRESS out."""

    def __init__(self, roster: Roster, *, domain_id: int, run_id: str = "", network: Optional[DdsNetwork] = None,
                 relayed: bool = False):
        super().__init__(SIM, 0, roster, domain_id=domain_id, run_id=run_id, network=network, relayed=relayed)
        n, r = roster.agents, roster.recorders
        pw = self.data_writer("pose")
        cw = self.writer("control", LATCHED_QOS)
        self.inputs = {"input": _DataIn(self, "input")}
        self.expect("pose writer -> " + ("relay and recorders" if relayed else "agents and recorders"), pw,
                    (1 if relayed else n) + r)
        self.expect("input reader <- " + ("relay" if relayed else "agents"), self.inputs["input"].reader,
                    1 if relayed else n)
        self.expect("control writer -> agents and recorders" + (" and relay" if relayed else ""), cw,
                    n + r + (1 if relayed else 0))
        self.heartbeat()


class RecorderTap(Node):
    """Sees every data sample as sent (KeepAll), with its receive and source times."""

    raise_on_stop = False

    def __init__(self, roster: Roster, ident: int = 0, *, domain_id: int, run_id: str = "",
                 network: Optional[DdsNetwork] = None, relayed: bool = False,
                 on_sample: Callable[[str, Any, Any, int, int], None]):
        super().__init__(RECORDER, ident, roster, domain_id=domain_id, run_id=run_id, network=network,
                         relayed=relayed)
        n = roster.agents
        self.collect_reports()
        self.on_sample = on_sample
        sent = tx_partition(run_id) if relayed else None  # what the senders sent, before the network
        for topic, count in (("pose", 1), ("candidate", n), ("input", n)):
            rd = self.reader(topic, RECORDER_QOS, sent)
            self.expect(f"{topic} reader <- writers", rd, count)
            self.add_pump(lambda rd=rd, topic=topic: self._take(topic, rd))
        self.expect("control reader <- simulator", self._control_r, 1)
        self.watch(SIM, 0)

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
