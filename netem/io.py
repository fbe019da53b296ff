"""The requests a process loop yields to whatever runs it: the sans-IO boundary of every loop.

The agent loop (:mod:`agents.process`), the communication policies
(:mod:`agents.policies`) and the simulator (:mod:`cosim.sim_process`) are
generators: they never call a transport, they yield :class:`Send` and
:class:`Receive` and get the answer back from ``yield``. Two drivers run them:

- :func:`netem.dds.drive` performs each request on a DDS node of a real process,
  blocking on the wall clock;
- :class:`netem.bus.VirtualBus` runs every loop of a run in one process on one
  virtual clock, through the same network model.

So both engines execute the same loop code with the same re-sends, deadlines
and timeouts; only time and transport differ. A loop reads the time from the
``now`` callable its driver gives it (wall or virtual seconds).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Generator, Union


@dataclass(frozen=True, slots=True)
class Send:
    """Publish ``msg`` on ``topic`` (the transport stamps its ``seq``); the answer is None."""

    topic: str
    msg: Any


@dataclass(frozen=True, slots=True)
class Receive:
    """Everything that arrived on ``topic`` since the last Receive of it, waiting at most ``timeout_s``
    for the first sample; the answer is a list (empty when the wait timed out)."""

    topic: str
    timeout_s: float


Request = Union[Send, Receive]
#: a process loop: yields requests, receives their answers
Loop = Generator[Request, Any, Any]
Clock = Callable[[], float]
