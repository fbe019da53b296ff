"""The fast CDR path equals cyclonedds' own serializer, byte for byte, both ways."""

from __future__ import annotations

from cyclonedds.idl._support import Endianness
from hypothesis import given, settings
from hypothesis import strategies as st

from netem.dds_types import to_idl
from netem.messages import Candidate, Input, Pose
from netem.wire import decode, encode, payload_size

i32 = st.integers(-2**31, 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)
f64 = st.floats(allow_nan=False)

candidates = st.builds(Candidate, sender=i32, k=i32, p=i32, codec=st.integers(0, 255), model=u32,
                       code=st.binary(max_size=400), seq=u32)
poses = st.builds(Pose, robot=i32, k=i32, x=f64, y=f64, theta=f64, seq=u32)
inputs = st.builds(Input, robot=i32, k=i32, v=f64, omega=f64, cost=f64, seq=u32)


@settings(max_examples=300, deadline=None)
@given(st.one_of(candidates, poses, inputs))
def test_encode_is_cyclonedds_serialize(msg):
    data = encode(msg)
    assert data == to_idl(msg).serialize(use_version_2=False)
    assert payload_size(msg) == len(data)


@settings(max_examples=300, deadline=None)
@given(st.one_of(candidates, poses, inputs))
def test_decode_inverts_both_serializers(msg):
    sample = to_idl(msg)
    data = sample.serialize(use_version_2=False)
    assert decode(type(msg), data) == msg
    # other encodings (another implementation's writer) go through the generic path
    big = sample.serialize(use_version_2=False, endianness=Endianness.Big)
    assert big[:4] != data[:4] and decode(type(msg), big) == msg
    assert decode(type(msg), sample.serialize(use_version_2=True)) == msg


def test_decoded_code_is_bytes():
    m = Candidate(sender=3, k=1, p=2, codec=6, model=0xDEADBEEF, code=bytes([1, 2, 255]), seq=9)
    out = decode(Candidate, encode(m))
    assert out.code == b"\x01\x02\xff" and isinstance(out.code, bytes) and out.model == 0xDEADBEEF


def test_the_codec_octet_saves_bytes_on_every_sample():
    """Issue 9, item 6: the codec id as an octet + 32-bit fingerprint instead of a string.

    Before, an autoencoder candidate carried e.g. "autoencoder10/1a2b3c4d5e/float16" (32
    characters + NUL + a 4-byte length): 37 bytes plus padding; now 1 + 3 padding + 4.
    """
    old_id = "autoencoder10/1a2b3c4d5e/float16"
    old_overhead = 4 + len(old_id) + 1  # string length, characters, NUL
    old_size = 4 + 12 + ((old_overhead + 3) & ~3) + 4 + 20 + 4  # header, ints, string, len, code, seq
    new = Candidate(sender=0, k=0, p=0, codec=6, model=1, code=bytes(20))
    assert payload_size(new) == 4 + 12 + 8 + 4 + 20 + 4 == 52
    assert old_size - payload_size(new) == 32
