"""Codecs on the agent side (numpy only): identity, autoencoder files, PCA, quantisation, ids."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agents.agent import Agent
from agents.codecs import (
    AutoencoderCodec,
    CodecError,
    IdentityCodec,
    ModelFileError,
    PCACodec,
    UniformQuantizer,
    make_codec,
)
from agents.codecs.modelfile import weights_digest, write_model
from agents.optimizer import DistributedOptimizer
from agents.settings import Bounds, CodecSettings
from cosim.config import model_path
from cosim.resources import shipped
from cosim.wiring import make_cost

H = 20
LOWER = np.array([-0.4, -math.pi / 8])
UPPER = np.array([0.4, math.pi / 8])
RNG = np.random.default_rng(7)


def random_u(n: int = 1, scale: float = 1.0) -> np.ndarray:
    return RNG.uniform(LOWER * scale, UPPER * scale, (n, H, 2))


def ae_card(sizes=(40, 30, 25, 10, 20, 35, 40), n_enc=3, zero_exact=False, act="tanh") -> dict:
    layers = [{"in": a, "out": b, "activation": "linear" if l in (n_enc - 1, len(sizes) - 2) else act}
              for l, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))]
    return {"kind": "autoencoder", "horizon": H, "zero_exact": zero_exact,
            "architecture": {"encoder_layers": n_enc, "layers": layers},
            "normalisation": {"type": "bounds", "lower": LOWER.tolist(), "upper": UPPER.tolist()}}


def ae_arrays(sizes=(40, 30, 25, 10, 20, 35, 40), seed=0) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for l, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        out[f"W{l}"] = rng.uniform(-1, 1, (b, a)) / math.sqrt(a)
        out[f"b{l}"] = rng.uniform(-1, 1, b) / math.sqrt(a)
    return out


@pytest.fixture
def ae_file(tmp_path):
    return write_model(tmp_path / "ae.json", ae_card(), ae_arrays())


def load_ae(path, dtype="float64", **kw):
    return AutoencoderCodec.from_file(str(path), H, LOWER, UPPER, dtype, **kw)


# -- identity: full communication ---------------------------------------------------------
def test_identity_round_trip_is_bit_exact():
    c = IdentityCodec(H)
    u = random_u()[0]
    u[0, 0], u[1, 1], u[2, 0] = -0.0, 5e-324, 1e-300  # signed zero, subnormal, tiny
    back = c.unpack(c.wire_id, c.fingerprint, c.pack(u))
    assert back.tobytes() == u.tobytes()
    assert c.payload_bytes == 320


def _lockstep(scenario, codec_settings, steps):
    """Agents of a scenario exchanging messages directly (lossless, lock-step)."""
    agents = []
    for i in range(scenario.n):
        opt = DistributedOptimizer(i=i, n=scenario.n, cost=make_cost(scenario), settings=scenario.controller)
        agents.append(Agent(opt, make_codec(codec_settings, H, scenario.controller.bounds)))
    z = np.array([[r.x, r.y, r.theta] for r in scenario.robots])  # held: only the wire is under test
    for k in range(steps):
        for a in agents:
            a.start_step(k, z)
        for p in range(scenario.controller.iterations):
            msgs = {a.i: a.propose(p) for a in agents}
            for a in agents:
                a.receive(p, {j: m for j, m in msgs.items() if j != a.i})
    return agents


def test_identity_float64_is_full_communication(paper_exact):
    """Every agent's view of every candidate is bit-identical: nothing was lost on the wire."""
    agents = _lockstep(paper_exact, CodecSettings(name="identity"), 5)
    assert agents[0].opt.view.tobytes() == agents[1].opt.view.tobytes()
    lossy = _lockstep(paper_exact, CodecSettings(name="identity", dtype="float16"), 5)
    assert lossy[0].opt.view.tobytes() != lossy[1].opt.view.tobytes()  # the check can fail


# -- autoencoder files ----------------------------------------------------------------------
def test_autoencoder_file_round_trip(ae_file):
    c = load_ae(ae_file)
    assert c.code_length == 10 and c.payload_bytes == 80
    u = random_u()[0]
    code = c.encode(u)
    assert code.shape == (10,) and c.decode(code).shape == (H, 2)
    # reference: the card's layers applied by hand in normalised units
    arr = ae_arrays()
    x = u.ravel() / np.tile(UPPER, H)
    for l in range(6):
        x = arr[f"W{l}"] @ x + arr[f"b{l}"]
        x = np.tanh(x) if l not in (2, 5) else x
    np.testing.assert_allclose(c.decode(code).ravel(), x * np.tile(UPPER, H), rtol=0, atol=1e-14)
    assert load_ae(ae_file, "float16").payload_bytes == 20


def test_zero_exact_decodes_the_zero_trajectory_to_zero(tmp_path):
    path = write_model(tmp_path / "ze.json", ae_card(zero_exact=True), ae_arrays())
    for dtype in ("float64", "float32", "float16"):
        c = load_ae(path, dtype)
        data = c.pack(np.zeros((H, 2)))
        assert data == bytes(len(data))  # the all-zero code
        assert np.all(c.unpack(c.wire_id, c.fingerprint, data) == 0.0)
    plain = load_ae(write_model(tmp_path / "p.json", ae_card(), ae_arrays()))
    assert np.max(np.abs(plain.decode(plain.encode(np.zeros((H, 2)))))) > 1e-3  # not so without


def test_codec_id_names_the_model_and_refuses_others(tmp_path, ae_file):
    a = load_ae(ae_file)
    b = load_ae(write_model(tmp_path / "other.json", ae_card(), ae_arrays(seed=1)))
    assert a.id != b.id and a.id.startswith("autoencoder10/")
    assert a.wire_id == b.wire_id == 4 and a.fingerprint != b.fingerprint  # same family, other weights
    with pytest.raises(CodecError, match="model fingerprint"):
        b.unpack(a.wire_id, a.fingerprint, a.pack(random_u()[0]))
    ident = IdentityCodec(H)
    with pytest.raises(CodecError, match="not this agent's codec"):
        a.unpack(ident.wire_id, ident.fingerprint, ident.pack(random_u()[0]))
    f16 = load_ae(ae_file, "float16")
    with pytest.raises(CodecError, match="'autoencoder/float64' is not this agent's codec 'autoencoder/float16'"):
        f16.unpack(a.wire_id, a.fingerprint, a.pack(random_u()[0]))
    with pytest.raises(CodecError, match="unknown codec id 200"):
        a.unpack(200, a.fingerprint, a.pack(random_u()[0]))


def test_every_codec_has_one_wire_id_and_the_idl_lists_the_table():
    """The names of the octet on the wire are one table, mirrored in messages.idl for other languages."""
    import re

    from agents.codecs import CODEC_IDS
    from tests.conftest import ROOT

    assert len(set(CODEC_IDS.values())) == len(CODEC_IDS) and all(0 < i < 256 for i in CODEC_IDS)
    idl = (ROOT / "netem" / "messages.idl").read_text()
    listed = {int(i): name for i, name in re.findall(r"//\s+(\d+)\s+([a-z]+/[a-z0-9]+)", idl)}
    assert listed == CODEC_IDS
    lower, upper = np.array([-0.4, -np.pi / 8]), np.array([0.4, np.pi / 8])
    for codec in (IdentityCodec(H), IdentityCodec(H, "float16"), UniformQuantizer(H, lower, upper, 4)):
        assert CODEC_IDS[codec.wire_id] == codec.wire_name


def test_agent_counts_a_foreign_codec_as_rejected(paper_exact, ae_file):
    agents = []
    for i, cs in enumerate([CodecSettings(name="identity"), CodecSettings(name="autoencoder", model=str(ae_file))]):
        opt = DistributedOptimizer(i=i, n=2, cost=make_cost(paper_exact), settings=paper_exact.controller)
        agents.append(Agent(opt, make_codec(cs, H, paper_exact.controller.bounds)))
    z = np.array([[r.x, r.y, r.theta] for r in paper_exact.robots])
    for a in agents:
        a.start_step(0, z)
    m0, m1 = agents[0].propose(0), agents[1].propose(0)
    assert agents[0].admit([m1]) == [] and agents[1].admit([m0]) == []
    agents[0].receive(0, {})
    assert agents[0].gate.rejected == {"codec": 1} and agents[1].gate.rejected == {"codec": 1}
    assert agents[0].stats.missing == 1


@pytest.mark.parametrize("mutate, match", [
    (lambda card, arr: card.update(format="other/0"), "format is 'other/0'"),
    (lambda card, arr: card.update(kind="pca"), "kind is 'pca'"),
    (lambda card, arr: card["architecture"]["layers"][1].update({"in": 31}), "layer 1"),
    (lambda card, arr: card["architecture"]["layers"][3].update(activation="swish"), "activation 'swish'"),
    (lambda card, arr: card["architecture"].pop("encoder_layers"), "architecture.encoder_layers"),
    (lambda card, arr: arr.update(W2=np.zeros((11, 25))), r"W\(11, 25\)"),
    (lambda card, arr: arr.pop("b5"), "weights hold"),
    (lambda card, arr: card["normalisation"].update(upper=[1.0, 1.0]), "trained for input bounds"),
])
def test_bad_model_files_give_a_clear_error(tmp_path, mutate, match):
    card, arr = ae_card(), ae_arrays()
    path = write_model(tmp_path / "bad.json", card, arr)
    card, arr = json.loads(path.read_text()), ae_arrays()
    mutate(card, arr)
    np.savez(path.with_suffix(".npz"), **arr)
    card["weights_sha256"] = weights_digest(arr)  # consistent digest: the shapes are what is wrong
    path.write_text(json.dumps(card))
    with pytest.raises(ModelFileError, match=match) as err:
        load_ae(path)
    assert "bad.json" in str(err.value)


def test_weights_that_do_not_belong_to_the_card_are_refused(tmp_path, ae_file):
    arr = ae_arrays()
    arr["W0"] = arr["W0"] * 1.001
    np.savez(ae_file.with_suffix(".npz"), **arr)
    with pytest.raises(ModelFileError, match=r"ae.npz: arrays do not match the card ae.json"):
        load_ae(ae_file)


def test_missing_files_and_scenario_mismatches_are_named(tmp_path, ae_file):
    with pytest.raises(ModelFileError, match="nothere.json' does not exist"):
        load_ae(tmp_path / "nothere.json")
    ae_file.with_suffix(".npz").unlink()
    with pytest.raises(ModelFileError, match="weights file .*ae.npz.* does not exist"):
        load_ae(ae_file)
    path = write_model(tmp_path / "h.json", ae_card(), ae_arrays())
    with pytest.raises(ModelFileError, match="takes 40 inputs.*H=10"):
        AutoencoderCodec.from_file(str(path), 10, LOWER, UPPER)
    with pytest.raises(ModelFileError, match="code_length=8 but this model's code has 10"):
        load_ae(path, code_length=8)
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="junk.json: not a readable JSON"):
        load_ae(tmp_path / "junk.json")


# -- PCA ------------------------------------------------------------------------------------
def _pca_file(tmp_path, rank=5):
    """A PCA model whose first ``rank`` directions span synthetic data of that rank."""
    basis, _ = np.linalg.qr(RNG.normal(size=(40, 40)))
    card = {"kind": "pca", "horizon": H, "centred": False,
            "normalisation": {"type": "bounds", "lower": LOWER.tolist(), "upper": UPPER.tolist()}}
    path = write_model(tmp_path / "pca.json", card,
                       {"components": basis.T, "singular_values": np.arange(40, 0, -1.0), "mean": np.zeros(40)})
    return path, basis[:, :rank]


def test_pca_reconstructs_data_in_its_span_exactly(tmp_path):
    path, span = _pca_file(tmp_path, rank=5)
    x = span @ RNG.uniform(-0.2, 0.2, (5, 50))  # normalised samples in the span, (40, 50)
    u = (x.T * np.tile(UPPER, H)).reshape(-1, H, 2)
    c5 = PCACodec.from_file(str(path), H, LOWER, UPPER, code_length=5)
    c4 = PCACodec.from_file(str(path), H, LOWER, UPPER, code_length=4)
    err5 = max(np.max(np.abs(c5.decode(c5.encode(ui)) - ui)) for ui in u)
    err4 = max(np.max(np.abs(c4.decode(c4.encode(ui)) - ui)) for ui in u)
    assert err5 <= 1e-14 and err4 > 1e-3
    assert np.all(c5.decode(c5.encode(np.zeros((H, 2)))) == 0.0)
    assert c5.id != c4.id and c5.payload_bytes == 40
    with pytest.raises(ModelFileError, match="code_length=41 but the model has 40"):
        PCACodec.from_file(str(path), H, LOWER, UPPER, code_length=41)


# -- uniform quantisation -------------------------------------------------------------------
@pytest.mark.parametrize("bits", [2, 5, 8, 12, 16])
def test_quantisation_error_within_half_a_step(bits):
    q = UniformQuantizer(H, LOWER, UPPER, bits)
    step = np.maximum(-LOWER, UPPER) / (2 ** (bits - 1) - 1)
    u = np.concatenate([random_u(200), LOWER * np.ones((1, H, 2)), UPPER * np.ones((1, H, 2))])
    for ui in u:
        back = q.unpack(q.wire_id, q.fingerprint, q.pack(ui))
        assert np.all(np.abs(back - ui) <= step / 2 * (1 + 1e-12))
    assert q.payload_bytes == math.ceil(40 * bits / 8) == len(q.pack(u[0]))
    assert np.all(q.unpack(q.wire_id, q.fingerprint, q.pack(np.zeros((H, 2)))) == 0.0)  # mid-tread: zero is a level


def test_quantisation_refuses_impossible_levels():
    q = UniformQuantizer(H, LOWER, UPPER, 4)  # levels 0..14 in 4 bits: 15 is not a level
    with pytest.raises(CodecError, match="level 15"):
        q.unpack(q.wire_id, q.fingerprint, bytes([0xFF]) * q.payload_bytes)


# -- configuration --------------------------------------------------------------------------
def test_settings_choose_the_codec_and_the_shipped_models_load():
    b = Bounds()

    def codec(**kw):  # what the scenario loader does: the model card becomes a path
        cs = CodecSettings(**kw)
        return make_codec(cs.model_copy(update={"model": str(model_path(cs))} if model_path(cs) else {}), H, b)

    assert isinstance(codec(), IdentityCodec)
    ae = codec(name="autoencoder", dtype="float16")
    assert ae.path == shipped("model", "autoencoder", "codec.model") and ae.payload_bytes == 20
    assert codec(name="pca", code_length=8).payload_bytes == 64
    assert codec(name="quantize", bits=6).payload_bytes == 30
    with pytest.raises(ModelFileError, match="codec.model: the autoencoder codec needs a model card"):
        make_codec(CodecSettings(name="autoencoder"), H, b)
    card = json.loads(shipped("model", "autoencoder", "m").read_text())
    assert card["dataset"]["scenarios"] == 2000 and card["training"]["epochs"] == 200 and card["zero_exact"]
    paper = json.loads(shipped("model", "autoencoder_paper", "m").read_text())
    assert not paper["zero_exact"] and paper["architecture"]["summary"] == "40-30-25-10 | 10-20-35-40"
