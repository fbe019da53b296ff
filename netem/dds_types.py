"""The DDS binding of :mod:`netem.messages`: ``IdlStruct`` types, topic names and QoS.

The same fields as the plain messages, as cyclonedds types with their keys, so
that any DDS program (C, C++, ROS 2 from ``messages.idl``) reads and writes our
topics. Only :mod:`netem.dds` uses this module; :func:`to_idl` and
:func:`from_idl` convert between the two worlds (the hot path of the data
topics skips them: :mod:`netem.wire` writes and reads their CDR bytes directly).

The structs are ``@final`` (plain CDR, no per-member headers: the smallest
payload, and what a program compiled from ``messages.idl`` expects). A
candidate's code is ``sequence<uint8>``, not ``octet``: with XTypes the two are
different element types and a reader built with ``octet`` does not match our
writers (measured).

QoS (docs/toolchain.md, "DDS"): every data topic is keyed by its sender and
keeps at least two samples per key (with KeepLast(1) round r+1 overwrites round
r before it is read), reliable (the only losses are the emulated ones of
:mod:`netem.links`), volatile (a late joiner gets no old rounds). Control topics
are reliable and transient-local, so a process that starts late still sees who
is ready, the stop command and the final reports.
"""

# No ``from __future__ import annotations``: cyclonedds resolves the field types
# from the live annotations and cannot resolve postponed (string) ones.

from dataclasses import dataclass, fields
from typing import Any

from cyclonedds.core import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import key
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.util import duration

from netem import messages as m


@dataclass
class Pose(IdlStruct, typename="dmpc::Pose"):
    robot: int32
    key("robot")
    k: int32
    x: float64
    y: float64
    theta: float64
    seq: uint32 = 0


@dataclass
class Candidate(IdlStruct, typename="dmpc::Candidate"):
    sender: int32
    key("sender")
    k: int32
    p: int32
    codec: uint8
    model: uint32
    code: sequence[uint8]
    seq: uint32 = 0


@dataclass
class Input(IdlStruct, typename="dmpc::Input"):
    robot: int32
    key("robot")
    k: int32
    v: float64
    omega: float64
    cost: float64
    seq: uint32 = 0


@dataclass
class Ready(IdlStruct, typename="dmpc::Ready"):
    role: str
    key("role")
    id: int32
    key("id")
    run: str
    state: int32
    pid: int32
    host: str
    detail: str


@dataclass
class Command(IdlStruct, typename="dmpc::Command"):
    source: str
    key("source")
    run: str
    kind: int32
    k: int32
    reason: str


@dataclass
class Report(IdlStruct, typename="dmpc::Report"):
    role: str
    key("role")
    id: int32
    key("id")
    run: str
    json: str


#: topic -> (DDS topic name, IDL type); ``dmpc_`` is a plain prefix (ROS 2 sees non-ROS topics)
TOPICS = {
    "pose": ("dmpc_pose", Pose),
    "candidate": ("dmpc_candidate", Candidate),
    "input": ("dmpc_input", Input),
    "ready": ("dmpc_ready", Ready),
    "control": ("dmpc_control", Command),
    "report": ("dmpc_report", Report),
}
_PLAIN = {idl: m.TOPICS[name] for name, (_, idl) in TOPICS.items()}
_IDL = {plain: idl for idl, plain in _PLAIN.items()}
_FIELDS = {idl: [f.name for f in fields(idl)] for idl in _PLAIN}


def to_idl(msg: Any) -> IdlStruct:
    """The DDS sample of a plain message."""
    idl = _IDL[type(msg)]
    return idl(**{f: getattr(msg, f) for f in _FIELDS[idl]})


def from_idl(sample: IdlStruct) -> Any:
    """The plain message of a DDS sample (a candidate's code as bytes)."""
    values = {f: getattr(sample, f) for f in _FIELDS[type(sample)]}
    if "code" in values:
        values["code"] = bytes(values["code"])
    return _PLAIN[type(sample)](**values)


# -- QoS ---------------------------------------------------------------------------------------
#: a reliable write blocks at most this long when the receiver's buffers are full
MAX_BLOCKING = duration(milliseconds=200)
#: samples a data reader may hold before it pushes back on the writers (flow control). Readers keep
#: every sample until the process takes it (KeepAll): with KeepLast a burst on one key -- re-sends,
#: or a stranger's flood under a real sender's id (measured) -- evicted a real round before it was
#: read, and a reliable reader does not ask for an evicted sample again.
READER_SAMPLES = 20_000
#: samples a data writer keeps until every reliable reader acknowledged them (KeepAll): a writer
#: never drops an unacknowledged sample, it waits (flow control). With KeepLast(8), then (128), a
#: recorder starved of CPU for ~0.2 s on a loaded host lost an input sample for good: the repair
#: request came after the sample had left the writer's history. Now a missed sample is impossible
#: by construction: if the readers fall this far behind, the writer blocks until they catch up.
WRITER_SAMPLES = 100_000
#: how long a write may wait for slow readers before it fails (naming the writer). Longer than the
#: participant lease (netem/ddsconfig.py): a write blocked by a killed reader that still looks matched
#: is released when the lease drops that reader, before this bound
WRITE_BLOCKING_S = 40.0
WRITE_BLOCKING = duration(seconds=WRITE_BLOCKING_S)
#: candidates, poses and inputs: reliable, volatile, KeepAll with resource limits
DATA_QOS = Qos(
    Policy.Reliability.Reliable(WRITE_BLOCKING),
    Policy.Durability.Volatile,
    Policy.History.KeepAll,
    Policy.ResourceLimits(max_samples=WRITER_SAMPLES, max_instances=-1, max_samples_per_instance=-1),
)
#: data readers also ignore the samples of their own participant (an agent does not hear itself)
DATA_READER_QOS = Qos(
    Policy.Reliability.Reliable(MAX_BLOCKING),
    Policy.Durability.Volatile,
    Policy.History.KeepAll,
    Policy.ResourceLimits(max_samples=READER_SAMPLES, max_instances=-1, max_samples_per_instance=-1),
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
