"""Message types exchanged by simulator, agents, recorder and launcher (mirrored in ``messages.idl``).

Data topics (the control loop, DESIGN.md "data flow of one time step"):

========  =============  ==========================  =====================================
topic     type           key                         writer -> readers
========  =============  ==========================  =====================================
pose      :class:`Pose`       robot                  simulator -> agents, recorder
candidate :class:`Candidate`  sender                 agent -> other agents, recorder
input     :class:`Input`      robot                  agent -> simulator, recorder
========  =============  ==========================  =====================================

Control topics (starting and stopping a run's processes together):

========  =============  ==========================  =====================================
ready     :class:`Ready`      role, id               every process -> everyone (handshake)
control   :class:`Command`    source                 simulator/launcher -> everyone
report    :class:`Report`     role, id               every process -> launcher, recorder
========  =============  ==========================  =====================================

Every data sample carries the time step ``k`` (and the iteration ``p`` for
candidates), never a wall-clock time, so engines and replays agree on order;
``seq`` is the sender's publication counter on that topic (re-sends get a new
one), so the recorder can tell re-sends from originals and find gaps.

The structs are ``@final`` (plain CDR, no per-member headers: the smallest
payload, and what a C, C++ or ROS 2 program compiled from ``messages.idl``
expects). The code of a candidate is ``sequence<uint8>``: the raw bytes of the
codec's wire dtype, so the transport never depends on a codec. ``uint8`` and not
``octet``: with XTypes the two are different element types and a reader built
with ``octet`` does not match our writers (measured).

QoS (named constants at the end of this module) follows the measurements in
DESIGN.md: every data topic is keyed by its sender and keeps at least two
samples per key (with KeepLast(1) round r+1 overwrites round r before it is
read), reliable (the only losses are the emulated ones of :mod:`netem.links`),
volatile (a late joiner gets no old rounds). Control topics are reliable and
transient-local, so a process that starts late still sees who is ready, the
stop command and the final reports.
"""

# No ``from __future__ import annotations``: cyclonedds resolves the field types
# from the live annotations and cannot resolve postponed (string) ones.

from dataclasses import dataclass
from enum import IntEnum

from cyclonedds.core import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import key
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.util import duration


@dataclass
class Pose(IdlStruct, typename="dmpc::Pose"):
    """Measured pose of one robot at the start of step k (simulator -> agents)."""

    robot: int32
    key("robot")
    k: int32
    x: float64
    y: float64
    theta: float64
    seq: uint32 = 0


@dataclass
class Candidate(IdlStruct, typename="dmpc::Candidate"):
    """Encoded candidate input trajectory u_i^[p+1] of one agent (agent -> agents)."""

    sender: int32
    key("sender")
    k: int32
    p: int32
    codec: str
    code: sequence[uint8]  # the code as raw bytes of the codec's wire dtype
    seq: uint32 = 0


@dataclass
class Input(IdlStruct, typename="dmpc::Input"):
    """Applied input u_i(k|k) and the agent's own view of J at step k (agent -> simulator)."""

    robot: int32
    key("robot")
    k: int32
    v: float64
    omega: float64
    cost: float64
    seq: uint32 = 0


class ReadyState(IntEnum):
    """``Ready.state``: where a process is in its life."""

    READY = 1  # every endpoint matched its expected peers; waiting for / running the run
    DONE = 2  # finished and reported
    FAILED = 3  # gave up; ``Ready.detail`` says why


@dataclass
class Ready(IdlStruct, typename="dmpc::Ready"):
    """Handshake: process (role, id) of run ``run`` has matched all the peers it needs."""

    role: str
    key("role")
    id: int32
    key("id")
    run: str
    state: int32
    pid: int32
    host: str
    detail: str


class CommandKind(IntEnum):
    """``Command.kind``."""

    START = 1  # the simulator saw every process ready and publishes the poses of step 0
    STOP = 2  # end the run (reason in ``Command.reason``); everyone reports and exits
    PROGRESS = 3  # the simulator completed step ``k`` (for progress displays; sparse)


@dataclass
class Command(IdlStruct, typename="dmpc::Command"):
    """Start/stop/progress announcements of the simulator or the launcher."""

    source: str
    key("source")
    run: str
    kind: int32
    k: int32
    reason: str


@dataclass
class Report(IdlStruct, typename="dmpc::Report"):
    """Final statistics of process (role, id) as a JSON object (schema: ``summary.json``)."""

    role: str
    key("role")
    id: int32
    key("id")
    run: str
    json: str


# -- topics ------------------------------------------------------------------------------------
#: topic name -> type; ``dmpc/`` is a plain prefix (ROS 2 would see them as non-ROS topics)
TOPICS = {
    "pose": ("dmpc_pose", Pose),
    "candidate": ("dmpc_candidate", Candidate),
    "input": ("dmpc_input", Input),
    "ready": ("dmpc_ready", Ready),
    "control": ("dmpc_control", Command),
    "report": ("dmpc_report", Report),
}
#: topics that carry the control loop's data and go through the emulated network
DATA_TOPICS = ("pose", "candidate", "input")

# -- QoS ---------------------------------------------------------------------------------------
#: a reliable write blocks at most this long when the receiver's buffers are full
MAX_BLOCKING = duration(milliseconds=200)
#: per-key history of data readers. ≥ 2 (measured: KeepLast(1) loses round r to round r+1
#: before it is read); 8 also absorbs a burst of wait-policy re-sends of one agent.
DATA_DEPTH = 8
#: per-key history of data writers: how many newer samples may be written before an
#: unacknowledged one is evicted. A reliable reader repairs a sample only while it is in the
#: writer's history; with 8, a recorder starved of CPU for ~8 lock-step steps (~0.2 s on a
#: loaded host) lost an input sample for good (no UDP drop: the repair came too late).
WRITER_DEPTH = 128
#: candidates, poses and inputs: reliable, volatile, KeepLast(WRITER_DEPTH) per sender key
DATA_QOS = Qos(
    Policy.Reliability.Reliable(MAX_BLOCKING),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(WRITER_DEPTH),
)
#: data readers also ignore the samples of their own participant (an agent does not hear itself)
DATA_READER_QOS = Qos(
    Policy.Reliability.Reliable(MAX_BLOCKING),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(DATA_DEPTH),
    Policy.IgnoreLocal.Participant,
)
#: the recorder must see every sample: KeepAll on its readers (history is not request/offered,
#: so this matches the KeepLast writers; it only keeps its own queue from overwriting)
RECORDER_QOS = Qos(
    Policy.Reliability.Reliable(MAX_BLOCKING),
    Policy.Durability.Volatile,
    Policy.History.KeepAll,
)
#: ready / control / report: reliable, transient-local (late joiners get them), latest per key
LATCHED_QOS = Qos(
    Policy.Reliability.Reliable(MAX_BLOCKING),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(4),
)
#: whether a topic is reliable (the wire-size model adds the RTPS heartbeat then)
RELIABLE = {name: True for name in TOPICS}

_SIZES: dict = {}


def payload_size(msg) -> int:
    """Serialized size of a data sample (cached per shape: only a candidate's codec and code vary)."""
    key = (type(msg), len(msg.codec), len(msg.code)) if isinstance(msg, Candidate) else (type(msg),)
    size = _SIZES.get(key)
    if size is None:
        size = _SIZES[key] = len(msg.serialize())
    return size
