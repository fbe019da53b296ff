"""The fast CDR path equals cyclonedds' own serializer, byte for byte, both ways."""

from __future__ import annotations

from cyclonedds.idl._support import Endianness
from hypothesis import given, settings
from hypothesis import strategies as st

from netem.messages import Candidate, Input, Pose
from netem.wire import decode, encode

i32 = st.integers(-2**31, 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)
f64 = st.floats(allow_nan=False)

candidates = st.builds(Candidate, sender=i32, k=i32, p=i32, codec=st.text(max_size=40),
                       code=st.binary(max_size=400), seq=u32)
poses = st.builds(Pose, robot=i32, k=i32, x=f64, y=f64, theta=f64, seq=u32)
inputs = st.builds(Input, robot=i32, k=i32, v=f64, omega=f64, cost=f64, seq=u32)


def same(a, b) -> bool:
    if isinstance(a, Candidate):
        return (a.sender, a.k, a.p, a.codec, bytes(a.code), a.seq) == (b.sender, b.k, b.p, b.codec, bytes(b.code), b.seq)
    return a == b


@settings(max_examples=300, deadline=None)
@given(st.one_of(candidates, poses, inputs))
def test_encode_is_cyclonedds_serialize(msg):
    assert encode(msg) == msg.serialize(use_version_2=False)


@settings(max_examples=300, deadline=None)
@given(st.one_of(candidates, poses, inputs))
def test_decode_inverts_both_serializers(msg):
    data = msg.serialize(use_version_2=False)
    assert same(decode(type(msg), data), msg)
    # other encodings (another implementation's writer) go through the generic path
    big = msg.serialize(use_version_2=False, endianness=Endianness.Big)
    assert big[:4] != data[:4] and same(decode(type(msg), big), msg)
    v2 = msg.serialize(use_version_2=True)
    assert same(decode(type(msg), v2), msg)


def test_decoded_code_is_bytes_and_unicode_codec_ids_survive():
    m = Candidate(sender=3, k=1, p=2, codec="autoencoder/µ-10", code=[1, 2, 255], seq=9)
    out = decode(Candidate, encode(m))
    assert out.code == b"\x01\x02\xff" and out.codec == "autoencoder/µ-10"
