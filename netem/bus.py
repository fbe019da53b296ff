"""The in-process engine's transport: every loop of a run on one virtual clock, through one network.

A :class:`VirtualBus` runs the process loops (generators yielding
:class:`netem.io.Send` / :class:`netem.io.Receive`: the agents' loops and the
simulator's) as a discrete-event simulation. It keeps only the virtual clock,
each node's received samples, and when each waiting loop wakes up; the network
is the same :class:`netem.network.Network` the DDS engine's medium relay runs.
Computing takes no virtual time; waiting does. Exactly one loop runs at a time,
in an order fixed by event times and a sequence number, so a run is
reproducible and the answer does not depend on the host's load.

Without a network (an ideal profile) a sample arrives at its receivers at the
instant it is sent, in publication order: what DDS on loopback delivers.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections import deque
from operator import attrgetter
from typing import Any, Callable, Optional

from dmpc.errors import RunError
from netem.io import Loop, Send
from netem.network import Network
from netem.settings import NetworkProfile
from netem.topology import Roster
from netem.wire import payload_size

#: tap(topic, sender node, message): sees every sample as it is sent (training data, tests)
Tap = Callable[[str, str, Any], None]


def _copier(cls: type) -> Callable[[Any, int], Any]:
    """``copy(msg, seq)``: what ``dataclasses.replace(msg, seq=seq)`` gives, without its per-call
    field inspection (the message's ``__init__`` still runs, with the same arguments)."""
    names = [f.name for f in dataclasses.fields(cls) if f.init and f.name != "seq"]
    get = attrgetter(*names)
    if len(names) == 1:
        return lambda msg, seq: cls(get(msg), seq=seq)
    return lambda msg, seq: cls(*get(msg), seq=seq)


#: a loop that polls this often in a row, at one instant, without waiting, would never let time pass
MAX_IDLE_POLLS = 100_000


def make_network(profile: NetworkProfile, seed: int, roster: Roster, dt: float):
    """The network a bus drives: netem's own models, or ns-3's channel (``backend: ns3``,
    :class:`netem.ns3_backend.Ns3Network`, same interface; close it after the run)."""
    if profile.backend == "ns3":
        from netem.ns3_backend import Ns3Network

        return Ns3Network(profile, seed, roster, dt)
    return Network(profile, seed, roster, dt)


class BusDeadlock(RunError):
    """Every loop waits without a bound and nothing is in flight: the run cannot go on."""


class _Proc:
    __slots__ = ("gen", "waiting", "token", "done", "result")

    def __init__(self, gen: Loop):
        self.gen: Loop = gen
        self.waiting: Optional[str] = None  # the topic its Receive waits on
        self.token = 0  # invalidates the timer of a wait that ended by an arrival
        self.done = False
        self.result: Any = None


class VirtualBus:
    """Discrete-event execution of a run's loops over one network (or an ideal one)."""

    def __init__(self, roster: Roster, network: Optional[Network] = None):
        self.roster, self.network = roster, network
        self.now = 0.0
        self.taps: list[Tap] = []
        self._procs: dict[str, _Proc] = {}
        self._inbox: dict[str, dict[str, list]] = {}
        self._ready: deque[tuple[str, Optional[str]]] = deque()  # (node, topic it receives on; None: start)
        self._timers: list[tuple[float, int, str, int]] = []
        self._order = itertools.count()
        self.sent: dict[tuple[str, str], int] = {}  # (node, topic) -> samples published
        self._copiers: dict[type, Callable[[Any, int], Any]] = {}
        self._receivers: dict[tuple[str, str], list[str]] = {}

    def clock(self) -> float:
        """The virtual time in seconds (what a loop's ``now`` returns)."""
        return self.now

    def spawn(self, name: str, loop: Loop) -> None:
        """Add the loop of node ``name`` (``agent0``, ``sim``); it starts when :meth:`run` runs."""
        self._procs[name] = _Proc(loop)
        self._inbox[name] = {}
        self._ready.append((name, None))

    def result(self, name: str) -> Any:
        """What node ``name``'s loop returned."""
        return self._procs[name].result

    # -- requests --------------------------------------------------------------------------------
    def _send(self, src: str, topic: str, msg: Any) -> None:
        key = (src, topic)
        n = self.sent.get(key, 0)
        self.sent[key] = n + 1
        copy = self._copiers.get(type(msg))
        if copy is None:
            copy = self._copiers[type(msg)] = _copier(type(msg))
        msg = copy(msg, n & 0xFFFFFFFF)  # a copy: a re-send must not alter a delivered one
        for tap in self.taps:
            tap(topic, src, msg)
        if self.network is not None:
            self.network.send(self.now, topic, src, msg, payload_size(msg))
            return
        receivers = self._receivers.get(key)
        if receivers is None:  # the roster is fixed for the run: ask it once per (node, topic)
            receivers = self._receivers[key] = self.roster.topology(topic, src)
        for dst in receivers:
            self._arrive(dst, topic, msg)

    def _arrive(self, dst: str, topic: str, msg: Any) -> None:
        box = self._inbox.get(dst)
        if box is None:  # no loop at that node (e.g. a test without a simulator)
            return
        got = box.get(topic)
        if got is None:
            box[topic] = [msg]
        else:
            got.append(msg)
        p = self._procs[dst]
        if p.waiting == topic:
            p.waiting = None
            p.token += 1
            self._ready.append((dst, topic))

    def _serve(self, name: str, req: Any) -> None:
        """Answer node ``name``'s requests until it waits for something that is not there yet."""
        p, box = self._procs[name], self._inbox[name]
        idle = 0  # empty zero-timeout receives in a row: a loop that polls without ever waiting
        try:
            while True:
                if type(req) is Send:
                    self._send(name, req.topic, req.msg)
                    req = p.gen.send(None)
                    continue
                got = box.pop(req.topic, None)
                if got or req.timeout_s <= 0.0:
                    idle = 0 if got else idle + 1
                    if idle > MAX_IDLE_POLLS:
                        raise BusDeadlock(f"{name} polls {req.topic!r} without waiting at t={self.now:.6g} s: "
                                          "its virtual time can never advance")
                    req = p.gen.send(got or [])
                    continue
                p.waiting = req.topic
                p.token += 1
                if req.timeout_s != math.inf:
                    heapq.heappush(self._timers, (self.now + req.timeout_s, next(self._order), name, p.token))
                return
        except StopIteration as done:
            p.done, p.result, p.waiting = True, done.value, None

    def _resume(self, name: str, topic: Optional[str]) -> None:
        p = self._procs[name]
        if p.done:
            return
        try:
            req = next(p.gen) if topic is None else p.gen.send(self._inbox[name].pop(topic, []))
        except StopIteration as done:
            p.done, p.result = True, done.value
            return
        self._serve(name, req)

    # -- the event loop -------------------------------------------------------------------------------
    def run(self, main: str) -> None:
        """Run until node ``main``'s loop returns; then close every other loop (GeneratorExit)."""
        procs, timers, ready = self._procs, self._timers, self._ready
        try:
            while not procs[main].done:
                if ready:
                    self._resume(*ready.popleft())
                    continue
                while timers and procs[timers[0][2]].token != timers[0][3]:
                    heapq.heappop(timers)  # stale: that wait ended with an arrival
                t_timer = timers[0][0] if timers else float("inf")
                arrived = self.network.run_until(t_timer) if self.network is not None else []
                if arrived:
                    self.now = max(self.now, arrived[0].t)
                    for d in arrived:
                        self._arrive(d.dst, d.topic, d.msg)
                    continue
                if not timers:
                    raise BusDeadlock(f"every loop waits without a bound at t={self.now:.6g} s")
                t, _, name, _ = heapq.heappop(timers)
                self.now = max(self.now, t)
                p = procs[name]
                topic, p.waiting = p.waiting, None
                p.token += 1
                self._resume(name, topic)
        finally:
            for p in procs.values():
                if not p.done:
                    p.gen.close()
