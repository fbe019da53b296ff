"""The agent's gate (issue 11, item 6): every received sample is checked once, before the optimizer.

Independent expectations: a sample is admitted exactly when it is a candidate of a
peer, of a plausible (k, p), in this agent's codec and length, finite and near the
input box; everything else is counted by reason and dropped, so it never
displaces a valid message; decode and validate never raise on any bytes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.codecs import IdentityCodec, UniformQuantizer
from agents.gate import MAX_AHEAD, REASONS, Gate
from agents.policies import NoWaitPolicy
from agents.settings import ControllerSettings, PolicySettings
from netem.messages import Candidate, Input, Pose
from tests.scripted import Script

H = 20
LOWER, UPPER = np.array([-0.4, -np.pi / 8]), np.array([0.4, np.pi / 8])
CODEC = IdentityCodec(H)


def gate(i=0, n=3, codec=CODEC) -> Gate:
    return Gate(i, n, codec, LOWER, UPPER, iterations=3)


def cand(j=1, k=5, p=0, u=None, codec=CODEC) -> Candidate:
    u = np.full((H, 2), 0.1) if u is None else u
    return Candidate(sender=j, k=k, p=p, codec=codec.wire_id, model=codec.fingerprint, code=codec.pack(u))


def test_valid_candidates_pass_once_and_their_copies_are_duplicates():
    g = gate()
    a, b = cand(1), cand(2, p=2)
    assert g.admit([a, b, dataclasses.replace(a, seq=7)], k_now=5) == [a, b]
    assert g.duplicates == 1 and not g.rejected
    assert np.array_equal(g.trajectory(a), np.full((H, 2), 0.1))


@pytest.mark.parametrize("msg, reason", [
    (Pose(robot=1, k=5, x=0.0, y=0.0, theta=0.0), "malformed"),
    (cand(j=7), "unknown_sender"),
    (cand(j=0), "unknown_sender"),  # this agent's own id: a stranger posing as us
    (cand(j=-1), "unknown_sender"),
    (cand(k=10**6), "implausible_step"),
    (cand(k=5 + MAX_AHEAD + 1), "implausible_step"),
    (cand(p=3), "implausible_step"),
    (cand(p=-1), "implausible_step"),
    (cand(k=2), "replay"),
    (cand(codec=IdentityCodec(H, "float16")), "codec"),
    (dataclasses.replace(cand(), model=123), "codec"),
    (dataclasses.replace(cand(), code=bytes(7)), "length"),
    (dataclasses.replace(cand(), code=np.full(2 * H, np.nan).tobytes()), "non_finite"),
    (cand(u=np.full((H, 2), 5.0)), "out_of_bounds"),
])
def test_each_kind_of_bad_sample_is_refused_and_counted_by_reason(msg, reason):
    g = gate()
    assert reason in REASONS
    assert g.admit([msg], k_now=5) == []
    assert g.rejected == {reason: 1}


def test_peers_decode_equal_bytes_once_and_still_check_the_codec_of_each_message():
    """The N - 1 receivers of a candidate in one run of the in-process engine share its decoding."""
    u = np.random.default_rng(3).uniform(-0.3, 0.3, (H, 2))
    first, second, table = gate(i=0), gate(i=2), {}
    first.share_decoding(table)
    second.share_decoding(table)
    msg = cand(1, u=u)
    assert first.admit([msg], k_now=5) == [msg] and second.admit([msg], k_now=5) == [msg]
    shared = first.trajectory(msg)
    assert second.trajectory(msg) is shared and np.array_equal(shared, u)
    assert not shared.flags.writeable  # one array for every receiver: nobody may change it
    other_model = dataclasses.replace(msg, p=1, model=msg.model ^ 1)
    assert second.admit([other_model], k_now=5) == [] and second.rejected == {"codec": 1}


def test_a_different_copy_of_an_admitted_candidate_is_a_conflict():
    """Two publishers claiming one (sender, k, p): only a stranger on the domain does that."""
    g = gate()
    real = cand(1, u=np.full((H, 2), 0.1))
    forged = cand(1, u=np.full((H, 2), -0.2))
    assert g.admit([real, forged], k_now=5) == [real] and g.rejected == {"conflict": 1}
    assert np.array_equal(g.trajectory(real), np.full((H, 2), 0.1))
    # garbage under the same key is refused for what it is: it is no second candidate of robot 1
    garbage = [dataclasses.replace(real, code=b"x" * 7), cand(1, u=np.full((H, 2), 9.0))]
    assert g.admit(garbage, k_now=5) == [] and g.rejected == {"conflict": 1, "length": 1, "out_of_bounds": 1}
    assert np.array_equal(g.trajectory(real), np.full((H, 2), 0.1))


def test_a_rejected_sample_never_displaces_a_valid_one():
    """800 bad samples around the genuine ones: the policy sees exactly the genuine ones, and each bad
    sample is counted once (not once per iteration it sat in the inbox)."""
    g = gate(n=2)
    pol = NoWaitPolicy(PolicySettings(name="no-wait", deadline_s=0.05), ControllerSettings())
    bad = [cand(j=9), cand(k=10**6), dataclasses.replace(cand(), code=b"x"), cand(u=np.full((H, 2), 9.0))] * 200
    arrivals = [(0.001 * (i % 20), m) for i, m in enumerate(bad)] + [(0.02, cand(1, k=5, p=0))]
    src = Script({"candidate": arrivals})
    inbox: dict = {}
    own = cand(0, k=5)
    src.run(pol.gather(5, 0, [1], inbox, src.now, own, 0.0, lambda msgs: g.admit(msgs, 5)))
    assert inbox[1] == cand(1, k=5, p=0) and pol.stats.deadline_misses == 0
    assert sum(g.rejected.values()) == 800


codecs = [IdentityCodec(H), IdentityCodec(H, "float16"), UniformQuantizer(H, LOWER, UPPER, 4)]


@settings(max_examples=400, deadline=None)
@given(codec_index=st.integers(0, len(codecs) - 1), sender=st.integers(-3, 5), k=st.integers(-5, 10**7),
       p=st.integers(-2, 5), wire=st.integers(0, 255), model=st.integers(0, 2**32 - 1),
       code=st.one_of(st.binary(max_size=400), st.just(None)), flip=st.integers(0, 10**6))
def test_random_and_mutated_samples_never_raise_and_admitted_ones_are_sound(codec_index, sender, k, p, wire,
                                                                             model, code, flip):
    codec = codecs[codec_index]
    g = gate(codec=codec)
    valid = cand(1, k=5, codec=codec)
    if code is None:  # mutate a valid code: flip one bit
        data = bytearray(valid.code)
        data[flip % len(data)] ^= 1 << (flip % 8)
        msg = dataclasses.replace(valid, code=bytes(data))
    else:
        msg = Candidate(sender=sender, k=k, p=p, codec=wire, model=model, code=code)
    admitted = g.admit([msg], k_now=5)
    if admitted:
        u = g.trajectory(msg)
        width = UPPER - LOWER
        assert np.isfinite(u).all() and (u >= LOWER - width / 2).all() and (u <= UPPER + width / 2).all()
        assert 0 < msg.sender < 3 and 0 <= msg.p < 3 and 4 <= msg.k <= 5 + MAX_AHEAD
    else:
        assert sum(g.rejected.values()) == 1


def test_the_simulator_refuses_inputs_that_no_controller_could_send():
    from cosim.plants import ExactUnicyclePlant
    from cosim.sim_process import Simulator

    class World(Script):
        def on_send(self, topic, msg):
            if topic == "pose" and msg.robot == 0:
                for r in (0, 1):  # a forged, impossible input first, then the real ones
                    self.add("input", self.t, Input(robot=r, k=msg.k, v=40.0, omega=0.0, cost=0.0))
                    self.add("input", self.t + 0.01, Input(robot=r, k=msg.k, v=0.1, omega=0.0, cost=1.0))
                self.add("input", self.t, Input(robot=5, k=msg.k, v=0.1, omega=0.0, cost=1.0))

    world = World()
    sim = Simulator(ExactUnicyclePlant(np.zeros((2, 3)), 0.25), world.now, n=2, steps=3, dt=0.25,
                    pacing="lockstep", input_timeout_s=1.0, input_bounds=(LOWER, UPPER))
    world.run(sim.run())
    r = sim.result
    assert r.steps_done == 3 and np.all(r.inputs[:, :, 0] == 0.1)
    assert r.rejected_inputs == {"out_of_bounds": 6, "unknown_robot": 3}
