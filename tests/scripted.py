"""A scripted driver for process loops (:mod:`netem.io`): samples arrive at scripted virtual times.

A loop under test yields ``Send``/``Receive``; :class:`Script` answers them on its
own virtual clock: a ``Receive(topic, t)`` returns what is due on that topic, or
waits (advancing the clock) at most ``t`` for the next scripted arrival. Every
``Send`` is recorded with its time, and :meth:`Script.on_send` lets a test react to
one (a peer answering, a sample lost).
"""

from __future__ import annotations

from typing import Any

from netem.io import Loop, Receive


class Script:
    """Scripted arrivals per topic, on a virtual clock that only waiting advances."""

    def __init__(self, arrivals: dict[str, list[tuple[float, Any]]] | None = None):
        self.t = 0.0
        self.arrivals: dict[str, list[tuple[float, Any]]] = {
            topic: sorted(items, key=lambda a: a[0]) for topic, items in (arrivals or {}).items()}
        self.sent: list[tuple[float, str, Any]] = []
        self.receives = 0

    def now(self) -> float:
        return self.t

    def add(self, topic: str, t: float, msg: Any) -> None:
        items = self.arrivals.setdefault(topic, [])
        items.append((t, msg))
        items.sort(key=lambda a: a[0])

    def on_send(self, topic: str, msg: Any) -> None:
        """What a sent sample causes (override in a test)."""

    def receive(self, topic: str, timeout_s: float) -> list:
        self.receives += 1
        items = self.arrivals.get(topic, [])
        due = [m for t, m in items if t <= self.t]
        if not due:
            nxt = [t for t, _ in items if t > self.t]
            self.t = nxt[0] if nxt and nxt[0] <= self.t + timeout_s else self.t + timeout_s
            due = [m for t, m in items if t <= self.t]
        self.arrivals[topic] = [(t, m) for t, m in items if t > self.t]
        return due

    def run(self, loop: Loop) -> Any:
        """Drive ``loop`` to its end; returns what it returns."""
        resp = None
        while True:
            try:
                req = loop.send(resp)
            except StopIteration as done:
                return done.value
            if type(req) is Receive:
                resp = self.receive(req.topic, req.timeout_s)
            else:
                self.sent.append((self.t, req.topic, req.msg))
                self.on_send(req.topic, req.msg)
                resp = None

    def sent_on(self, topic: str) -> list[tuple[float, Any]]:
        return [(t, m) for t, tp, m in self.sent if tp == topic]
