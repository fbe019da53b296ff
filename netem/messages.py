"""Message types exchanged by simulator, agents, recorder and launcher: plain, transport-neutral data.

Data topics (the control loop, docs/architecture.md "data flow of one time step"):

========  ==================  ==========  =====================================
topic     type                key         writer -> readers
========  ==================  ==========  =====================================
pose      :class:`Pose`       robot       simulator -> agents, recorder
candidate :class:`Candidate`  sender      agent -> other agents, recorder
input     :class:`Input`      robot       agent -> simulator, recorder
========  ==================  ==========  =====================================

Control topics (starting and stopping a run's processes together):

========  ==================  ==========  =====================================
ready     :class:`Ready`      role, id    every process -> everyone (handshake)
control   :class:`Command`    source      simulator/launcher -> everyone
report    :class:`Report`     role, id    every process -> launcher, recorder
========  ==================  ==========  =====================================

Every data sample carries the time step ``k`` (and the iteration ``p`` for
candidates), never a wall-clock time, so engines and replays agree on order;
``seq`` is the sender's publication counter on that topic (re-sends get a new
one), so the recorder can tell re-sends from originals and find gaps.

These are plain dataclasses: the in-memory engine, the training pipeline and
the agents use them without any DDS library. The DDS binding (the same types as
``IdlStruct`` with keys and QoS, mirrored in ``messages.idl`` for C, C++ and
ROS 2 programs) is :mod:`netem.dds_types`; their CDR bytes are :mod:`netem.wire`.

A candidate's codec travels as one octet, ``codec`` (the table of names is
:data:`agents.codecs.CODEC_IDS`), plus ``model``, a 32-bit fingerprint of the
codec's parameters (its weights, code length, bits), so a receiver refuses a
code made by another model; the code itself is raw bytes of the codec's wire
dtype, so transports never depend on codecs.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


@dataclass(slots=True)
class Pose:
    """Measured pose of one robot at the start of step k (simulator -> agents)."""

    robot: int
    k: int
    x: float
    y: float
    theta: float
    seq: int = 0


@dataclass(slots=True)
class Candidate:
    """Encoded candidate input trajectory u_i^[p+1] of one agent (agent -> agents), paper eq. 16."""

    sender: int
    k: int
    p: int
    codec: int  # octet: codec family and wire dtype (agents.codecs.CODEC_IDS)
    model: int  # uint32: fingerprint of the codec's parameters
    code: bytes  # the code as raw bytes of the codec's wire dtype
    seq: int = 0


@dataclass(slots=True)
class Input:
    """Applied input u_i(k|k) and the agent's own view of J at step k (agent -> simulator)."""

    robot: int
    k: int
    v: float
    omega: float
    cost: float
    seq: int = 0


class ReadyState(IntEnum):
    """``Ready.state``: where a process is in its life."""

    READY = 1  # every endpoint matched its expected peers; waiting for / running the run
    DONE = 2  # finished and reported
    FAILED = 3  # gave up; ``Ready.detail`` says why


@dataclass(slots=True)
class Ready:
    """Handshake: process (role, id) of run ``run`` has matched all the peers it needs."""

    role: str
    id: int
    run: str
    state: int
    pid: int
    host: str
    detail: str


class CommandKind(IntEnum):
    """``Command.kind``."""

    START = 1  # the simulator saw every process ready and publishes the poses of step 0
    STOP = 2  # end the run (reason in ``Command.reason``); everyone reports and exits
    PROGRESS = 3  # the simulator completed step ``k`` (for progress displays; sparse)


@dataclass(slots=True)
class Command:
    """Start/stop/progress announcements of the simulator or the launcher."""

    source: str
    run: str
    kind: int
    k: int
    reason: str


@dataclass(slots=True)
class Report:
    """Final statistics of process (role, id) as a JSON object (schema: ``summary.json``)."""

    role: str
    id: int
    run: str
    json: str


#: topic -> message type; the DDS topic names are in :mod:`netem.dds_types`
TOPICS: dict[str, type] = {
    "pose": Pose,
    "candidate": Candidate,
    "input": Input,
    "ready": Ready,
    "control": Command,
    "report": Report,
}
#: topics that carry the control loop's data and go through the emulated network
DATA_TOPICS = ("pose", "candidate", "input")
