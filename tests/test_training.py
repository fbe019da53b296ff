"""The training pipeline on a small generated data set: data, one autoencoder definition, learning, export, PCA."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from agents.codecs import AutoencoderCodec, PCACodec  # noqa: E402
from agents.codecs.autoencoder import HIDDEN_ACTIVATIONS, Architecture  # noqa: E402
from agents.codecs.modelfile import read_model, write_model  # noqa: E402
from cosim.experiments import training_data as tgen  # noqa: E402
from cosim.resources import shipped  # noqa: E402
from training import dataset as tdata  # noqa: E402
from training.fit import FitSettings, evaluate, export, fit, normalise, split_by_scenario, with_arch  # noqa: E402
from training.mlp import TorchAutoencoder  # noqa: E402
from training.pca import fit_and_export, fit_pca, reconstruction_mse  # noqa: E402

H = 20
LOWER = np.array([-0.4, -math.pi / 8])
UPPER = np.array([0.4, math.pi / 8])
SMALL = tgen.Recipe(scenarios=6, seed=3, duration_s=10.0)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """Six 10-s training scenarios: 6 x 40 steps x 3 iterations x 2 robots = 1440 candidates."""
    path = tmp_path_factory.mktemp("data") / "small.parquet"
    tgen.generate(SMALL, path, workers=1)
    return path, tdata.load(path)


def test_data_file_holds_every_candidate_with_its_scenario(small):
    path, ds = small
    assert len(ds) == 6 * 40 * 3 * 2 and ds.u.shape == (1440, 40)
    assert np.array_equal(np.unique(ds.scenario), np.arange(6))
    assert set(np.unique(ds.p)) == {0, 1, 2} and set(np.unique(ds.sender)) == {0, 1}
    assert np.all(ds.u[:, 0::2] <= 0.4 + 1e-12) and np.all(np.abs(ds.u[:, 1::2]) <= math.pi / 8 + 1e-12)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["sha256"] == ds.sha256 and meta["recipe"]["plant"] == "exact_unicycle"
    # the first candidate of a scenario is the warm start 0.2·upper plus one weighted step
    first = ds.u[(ds.scenario == 0) & (ds.k == 0) & (ds.p == 0)]
    assert first.shape == (2, 40)


def test_scenarios_are_seeded_and_independent_of_the_worker_split(small):
    _, ds = small
    s1, k1, p1, u1, _ = tgen.record_scenario(SMALL, 4)
    assert np.array_equal(u1, ds.u[ds.scenario == 4])  # recomputed alone == recorded in the batch
    doc = SMALL.scenario_doc(4)
    assert doc["plant"] == {"model": "exact_unicycle"} and doc["formation"]["goal"] == {"x": 0.0, "y": 0.0, "theta": 0.0}
    r = math.dist(*[(o[0], o[1]) for o in doc["formation"]["offsets"]])
    assert r == pytest.approx(2.0)  # two robots on a 1 m circle
    assert SMALL.scenario_doc(5)["robots"] != doc["robots"]


def test_tampered_data_is_refused(small, tmp_path):
    _, ds = small
    ds2 = tdata.Dataset(ds.scenario, ds.sender, ds.k, ds.p, ds.u.copy(), dict(ds.meta))
    ds2.u[0, 0] += 1e-9
    tdata.save(ds2, tmp_path / "t.parquet")
    with pytest.raises(tdata.DatasetError, match="content hash"):
        tdata.load(tmp_path / "t.parquet")
    with pytest.raises(tdata.DatasetError, match="does not exist"):
        tdata.load(tmp_path / "none.parquet")


def test_split_is_by_scenario_and_seeded():
    sc = np.repeat(np.arange(20), 7)
    tr, va, te = split_by_scenario(sc, (0.7, 0.1, 0.2), seed=1)
    sets = [set(sc[i]) for i in (tr, va, te)]
    assert [len(s) for s in sets] == [14, 2, 4] and not (sets[0] & sets[1] or sets[0] & sets[2] or sets[1] & sets[2])
    assert len(tr) + len(va) + len(te) == len(sc)
    assert np.array_equal(tr, split_by_scenario(sc, (0.7, 0.1, 0.2), seed=1)[0])


def _card(arch: Architecture) -> dict:
    return {"kind": "autoencoder", "horizon": H, "zero_exact": arch.zero_exact, "architecture": arch.card(),
            "normalisation": {"type": "bounds", "lower": LOWER.tolist(), "upper": UPPER.tolist()}}


@pytest.mark.parametrize("act", HIDDEN_ACTIVATIONS)
@pytest.mark.parametrize("zero_exact", [False, True])
def test_torch_module_of_the_spec_and_numpy_codec_agree(tmp_path, act, zero_exact):
    """One definition: the torch module built from the spec and the numpy codec read from its file."""
    arch = Architecture(encoder=(26, 15), code_length=8, decoder=(25, 30), activation=act, zero_exact=zero_exact)
    net = TorchAutoencoder(arch, LOWER, UPPER, seed=5, dtype=torch.float64)
    path = write_model(tmp_path / "ae.json", _card(arch), net.arrays())
    codec = AutoencoderCodec.from_file(path, H, LOWER, UPPER)
    assert codec.arch == arch and Architecture.from_card(json.loads(path.read_text()), path) == arch
    u = np.random.default_rng(1).uniform(LOWER, UPPER, (64, H, 2))
    u[0] = 0.0
    with torch.no_grad():
        t_code = net.encode(torch.from_numpy(u.reshape(64, -1))).numpy()
        t_out = net.decode(torch.from_numpy(t_code)).numpy()
    n_code = np.array([codec.encode(x) for x in u])
    np.testing.assert_allclose(n_code, t_code, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array([codec.decode(c).ravel() for c in n_code]), t_out, rtol=0, atol=1e-12)
    if zero_exact:
        assert np.all(n_code[0] == 0.0) and np.all(codec.decode(n_code[0]) == 0.0)


@pytest.mark.parametrize("name", ["autoencoder", "autoencoder_paper"])
def test_shipped_models_give_the_recorded_codes_bit_for_bit(name):
    """Codes and reconstructions recorded with the codec before the one-spec refactor (commit b9a3feb) for
    ``autoencoder``, and when ``autoencoder_paper`` was retrained (commit after 8474000, same codec code)."""
    ref = np.load(Path(__file__).parent / "data" / "shipped_autoencoder_codes.npz")
    codec = AutoencoderCodec.from_file(shipped("model", name, "m"), H, LOWER, UPPER)
    if str(ref[f"{name}_sha256"]) != codec.card["weights_sha256"]:
        pytest.fail(f"{name}: shipped weights changed; record new reference codes for them")
    codes = np.array([codec.encode(x) for x in ref["u"]])
    assert np.array_equal(codes, ref[f"{name}_code"])
    assert np.array_equal(np.array([codec.decode(c) for c in codes]), ref[f"{name}_decoded"])
    card, arrays = read_model(codec.path, "autoencoder")
    net = TorchAutoencoder.from_model(card, arrays)
    with torch.no_grad():
        t_code = net.encode(torch.from_numpy(ref["u"].reshape(len(codes), -1))).numpy()
    np.testing.assert_allclose(codes, t_code, rtol=0, atol=1e-12)


def test_training_learns_beyond_pca_with_fewer_components(small):
    """Held-out reconstruction of a code-5 network after 40 epochs: 8x below the untrained network, and below
    PCA with 3 components fitted on the same training split (an independent linear reference)."""
    _, ds = small
    s = with_arch(FitSettings(epochs=40, batch=64, lr=0.01, schedule="cosine"), code_length=5)
    tr, _, te = split_by_scenario(ds.scenario, s.split, s.seed)
    x = normalise(ds.u, H)
    comps, _, mean = fit_pca(x[tr])
    pca3 = reconstruction_mse(x[te], comps, mean, 3)
    untrained = evaluate(TorchAutoencoder(s.arch, LOWER, UPPER, seed=s.seed), torch.from_numpy(x[te].astype(np.float32)))
    res = fit(ds, s)
    vals = [h["val_mse"] for h in res.history]
    assert res.val_mse == min(vals) and res.best_epoch == 1 + int(np.argmin(vals))
    assert res.test_mse < untrained / 8, (untrained, res.test_mse)
    assert res.test_mse < pca3, (pca3, res.test_mse)
    assert res.samples["train"] + res.samples["validation"] + res.samples["test"] == len(ds)


@pytest.mark.parametrize("zero_exact", [False, True])
def test_exported_model_in_numpy_equals_the_trained_network(small, tmp_path, zero_exact):
    _, ds = small
    res = fit(ds, with_arch(FitSettings(epochs=2, batch=128), zero_exact=zero_exact))
    path = export(res, ds, tmp_path / "ae.json")
    card = json.loads(path.read_text())
    for key in ("architecture", "normalisation", "dataset", "metrics", "training", "versions"):
        assert key in card
    assert card["dataset"]["sha256"] == ds.sha256 and card["architecture"]["summary"] == "40-30-25-10 | 10-20-35-40"
    assert card["metrics"]["test_mse"] == pytest.approx(res.test_mse) and card["zero_exact"] == zero_exact
    assert (tmp_path / "ae_loss.png").stat().st_size > 0 and (tmp_path / "ae_history.csv").exists()
    codec = AutoencoderCodec.from_file(str(path), H, LOWER, UPPER)
    u = np.concatenate([ds.u[::50], np.zeros((1, 40))])
    n_out = np.array([codec.decode(codec.encode(x.reshape(H, 2))).ravel() for x in u])
    # the float32 network that was trained gives the same reconstructions (to float32 rounding)
    with torch.no_grad():
        y = res.net(torch.from_numpy(normalise(u, H).astype(np.float32)))
    np.testing.assert_allclose(y.double().numpy() * np.tile(UPPER, H), n_out, rtol=0, atol=1e-5)
    if zero_exact:
        assert np.all(n_out[-1] == 0.0)


def test_pca_fit_on_the_training_split(small, tmp_path):
    _, ds = small
    path, metrics = fit_and_export(ds, tmp_path / "pca.json")
    assert metrics["40"]["test_mse"] < 1e-25  # all components: lossless
    mses = [metrics[str(k)]["validation_mse"] for k in (1, 3, 5, 10, 40)]
    assert all(a >= b for a, b in zip(mses, mses[1:]))
    arr = np.load(path.with_suffix(".npz"))
    np.testing.assert_allclose(arr["components"] @ arr["components"].T, np.eye(40), atol=1e-12)
    codec = PCACodec.from_file(str(path), H, LOWER, UPPER, code_length=10)
    u = ds.u[7].reshape(H, 2)
    x = normalise(ds.u[7:8], H)[0]
    v = arr["components"][:10]
    np.testing.assert_allclose(codec.decode(codec.encode(u)).ravel(), (v.T @ (v @ x)) * np.tile(UPPER, H), atol=1e-14)


def test_search_stores_and_plots_its_trials(small, tmp_path):
    from training.search import SPACE, run_search

    _, ds = small
    summary = run_search(ds, tmp_path / "search", trials=2, max_epochs=1, seed=0)
    assert summary["trials"] == 2 and summary["budget"]["max_epochs"] == 1
    assert summary["best"]["code_length"] in SPACE["code_length"]
    for name in ("trials.csv", "summary.json", "search.png", "study.db"):
        assert (tmp_path / "search" / name).stat().st_size > 0
    again = run_search(ds, tmp_path / "search", trials=1, max_epochs=1, seed=0)
    assert again["trials"] == 3  # the study is resumed, not restarted


def test_train_commands_end_to_end(small, tmp_path, capsys):
    from cosim.cli import main

    data, model = tmp_path / "d.parquet", tmp_path / "m.json"
    assert main(["train", "data", "--scenarios", "2", "--workers", "1", "--quiet", "--out", str(data)]) == 0
    assert "recorded 1920 candidates of 2 scenarios" in capsys.readouterr().out
    assert main(["train", "fit", "--data", str(data), "--epochs", "1", "--quiet"]) == 2
    assert "leaves a set empty" in capsys.readouterr().err  # 2 scenarios cannot be split 70/10/20
    data = small[0]
    assert main(["train", "fit", "--data", str(data), "--epochs", "1", "--code-length", "5", "--zero-exact",
                 "--quiet", "--out", str(model)]) == 0
    card = json.loads(model.read_text())
    assert card["zero_exact"] and card["architecture"]["code_length"] == 5
    tuned = tmp_path / "tuned.json"
    assert main(["train", "fit", "--data", str(data), "--epochs", "2", "--code-length", "5", "--zero-exact",
                 "--init", str(model), "--schedule", "cosine", "--lr", "1e-9", "--quiet", "--out", str(tuned)]) == 0
    start, after = np.load(model.with_suffix(".npz")), np.load(tuned.with_suffix(".npz"))
    assert json.loads(tuned.read_text())["training"]["init"] == str(model)
    np.testing.assert_allclose(after["W0"], start["W0"], rtol=0, atol=1e-6)  # lr 1e-9: the weights it started from
    capsys.readouterr()
    assert main(["train", "fit", "--data", str(data), "--epochs", "1", "--init", str(model), "--quiet",
                 "--out", str(tmp_path / "x.json")]) == 2
    assert "are not the ones to train" in capsys.readouterr().err  # code length 10, not zero-exact
    assert main(["train", "pca", "--data", str(data), "--out", str(tmp_path / "p.json")]) == 0
    assert main(["train", "fit", "--data", str(tmp_path / "none.parquet")]) == 2
    assert "none.parquet' does not exist" in capsys.readouterr().err
