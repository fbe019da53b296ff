"""CDR bytes of the three data messages (the hot path), checked against cyclonedds' serializer.

cyclonedds' generic (de)serializer walks a type member by member in Python:
~15-20 µs per Candidate, most of an agent's CPU per message on these machines.
Pose, Candidate and Input are ``@final`` structs of fixed layout
(:mod:`netem.dds_types`), so their plain-CDR bytes (XCDR1, little-endian: what
our writers emit) are a few ``struct`` calls on the plain messages of
:mod:`netem.messages`. :func:`decode` reads exactly that encoding and hands
anything else (big-endian or XCDR2 samples from another implementation) to the
generic deserializer; :func:`encode` produces byte for byte what cyclonedds'
``serialize()`` does (``tests/test_netem_wire.py`` holds both to it).

:func:`payload_size` is the serialized size the network emulation charges; it
needs no DDS library, so the in-memory engine counts the same bytes as DDS.
"""

from __future__ import annotations

import struct
from typing import Any

from netem.messages import Candidate, Input, Pose

_LE_XCDR1 = b"\x00\x01\x00\x00"
_POSE = struct.Struct("<4xiidddI")  # header, robot, k, x, y, theta (8-aligned after the header), seq
_INPUT = struct.Struct("<4xiidddI")  # header, robot, k, v, omega, cost, seq
_HEAD = struct.Struct("<4xiiiB3xII")  # header, sender, k, p, codec (octet + 3 pad), model, code length
_U32 = struct.Struct("<I")
_HEAD_BYTES = _HEAD.size  # 28: where the code starts


def _pad4(n: int) -> int:
    return (n + 3) & ~3


def encode(msg: Any) -> bytes:
    """XCDR1 little-endian bytes of a Pose, Candidate or Input (with the 4-byte encapsulation header)."""
    t = type(msg)
    if t is Candidate:
        code = bytes(msg.code)
        head = _HEAD.pack(msg.sender, msg.k, msg.p, msg.codec, msg.model, len(code))
        body = _HEAD_BYTES - 4 + len(code)  # offset after the encapsulation header
        return b"".join((_LE_XCDR1, head[4:], code, b"\x00" * (_pad4(body) - body), _U32.pack(msg.seq)))
    if t is Pose:
        return _LE_XCDR1 + _POSE.pack(msg.robot, msg.k, msg.x, msg.y, msg.theta, msg.seq)[4:]
    if t is Input:
        return _LE_XCDR1 + _INPUT.pack(msg.robot, msg.k, msg.v, msg.omega, msg.cost, msg.seq)[4:]
    raise TypeError(f"no CDR fast path for {t.__name__}")


def decode(kind: type, data: bytes) -> Any:
    """The plain message of type ``kind`` in ``data`` (a serialized sample with its encapsulation header)."""
    if data[:4] != _LE_XCDR1:
        return _generic(kind, data)
    if kind is Candidate:
        sender, k, p, codec, model, n = _HEAD.unpack_from(data)
        end = _HEAD_BYTES + n
        (seq,) = _U32.unpack_from(data, 4 + _pad4(end - 4))
        return Candidate(sender, k, p, codec, model, data[_HEAD_BYTES:end], seq)
    if kind is Pose:
        return Pose(*_POSE.unpack_from(data))
    if kind is Input:
        return Input(*_INPUT.unpack_from(data))
    return _generic(kind, data)


def _generic(kind: type, data: bytes) -> Any:
    """Any other encoding, through cyclonedds' deserializer (the only DDS import of this module)."""
    from netem.dds_types import TOPICS, from_idl

    idl = next(t for _, t in TOPICS.values() if t.__name__ == kind.__name__)
    return from_idl(idl.deserialize(data))


def payload_size(msg: Any) -> int:
    """Serialized size of a data sample in bytes: what DDS puts into the RTPS DATA submessage."""
    if type(msg) is Candidate:
        return _pad4(_HEAD_BYTES + len(msg.code)) + 4
    if type(msg) in (Pose, Input):
        return _POSE.size
    raise TypeError(f"no CDR size for {type(msg).__name__}")
