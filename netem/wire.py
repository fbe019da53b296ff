"""Fast CDR encoding of the three data types (the hot path), checked against cyclonedds.

cyclonedds' generic (de)serializer walks the type member by member in Python:
~15-20 µs per Candidate, which is most of an agent's CPU per message on these
machines. Pose, Candidate and Input are ``@final`` structs of fixed layout, so
their plain-CDR (XCDR1, little-endian: what our writers emit) bytes are a few
``struct`` calls. :func:`decode` handles exactly that encoding and hands anything
else (big-endian or XCDR2 samples from another implementation) to the generic
deserializer; :func:`encode` produces byte for byte what ``msg.serialize()``
does (``tests/test_netem_wire.py`` holds both to it).

A decoded candidate's ``code`` is a ``bytes`` object (not a list of ints): the
agent and the recorder use it as bytes anyway.
"""

from __future__ import annotations

import struct
from typing import Any, Optional

from netem.messages import Candidate, Input, Pose

_LE_XCDR1 = b"\x00\x01\x00\x00"
_POSE = struct.Struct("<4xiidddI")  # header, robot, k, x, y, theta (8-aligned after the header), seq
_INPUT = struct.Struct("<4xiidddI")  # header, robot, k, v, omega, cost, seq
_HEAD3 = struct.Struct("<4xiiiI")  # header, sender, k, p, codec length (with NUL)
_U32 = struct.Struct("<I")


def _pad4(n: int) -> int:
    return (n + 3) & ~3


def encode(msg: Any) -> Optional[bytes]:
    """XCDR1 little-endian bytes of a Pose/Candidate/Input (None for other types)."""
    t = type(msg)
    if t is Candidate:
        codec = msg.codec.encode("utf-8") + b"\x00"
        code = bytes(msg.code)
        head = _HEAD3.pack(msg.sender, msg.k, msg.p, len(codec))
        body = len(head) - 4 + len(codec)  # offset after the encapsulation header
        pad = _pad4(body) - body
        body += pad + 4 + len(code)
        tail = _pad4(body) - body
        return b"".join((_LE_XCDR1, head[4:], codec, b"\x00" * pad, _U32.pack(len(code)), code,
                         b"\x00" * tail, _U32.pack(msg.seq)))
    if t is Pose:
        return _LE_XCDR1 + _POSE.pack(msg.robot, msg.k, msg.x, msg.y, msg.theta, msg.seq)[4:]
    if t is Input:
        return _LE_XCDR1 + _INPUT.pack(msg.robot, msg.k, msg.v, msg.omega, msg.cost, msg.seq)[4:]
    return None


def decode(dtype: type, data: bytes) -> Any:
    """The message in ``data`` (serialized sample with its 4-byte encapsulation header)."""
    if data[:4] != _LE_XCDR1:
        return dtype.deserialize(data)
    if dtype is Candidate:
        sender, k, p, n = _HEAD3.unpack_from(data)
        off = 20
        codec = data[off:off + n - 1].decode("utf-8")
        off = 4 + _pad4(off - 4 + n)
        (m,) = _U32.unpack_from(data, off)
        off += 4
        code = data[off:off + m]
        off = 4 + _pad4(off - 4 + m)
        (seq,) = _U32.unpack_from(data, off)
        return Candidate(sender=sender, k=k, p=p, codec=codec, code=code, seq=seq)
    if dtype is Pose:
        robot, k, x, y, theta, seq = _POSE.unpack_from(data)
        return Pose(robot=robot, k=k, x=x, y=y, theta=theta, seq=seq)
    if dtype is Input:
        robot, k, v, omega, cost, seq = _INPUT.unpack_from(data)
        return Input(robot=robot, k=k, v=v, omega=omega, cost=cost, seq=seq)
    return dtype.deserialize(data)
