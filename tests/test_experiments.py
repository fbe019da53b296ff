"""The experiments: whole result directories, and the network effect against an analytic load."""

from __future__ import annotations

import argparse
import csv

import pytest
import yaml

from agents.codecs import make_codec
from agents.settings import Bounds, CodecSettings
from cosim.config import model_path
from cosim.experiments import compare, network
from cosim.experiments.batch import run_one
from cosim.outputs import MANIFEST
from netem.links import wire_bytes
from netem.messages import Candidate
from netem.wire import payload_size
from tests.conftest import ROOT

PAPER = ROOT / "configs" / "scenarios" / "paper_example_n2.yaml"


@pytest.mark.slow
def test_example_writes_a_whole_directory_and_every_codec_converges(tmp_path):
    out = tmp_path / "example"
    args = argparse.Namespace(comparison="example", scenario=PAPER, duration=60.0, out=out, workers=2, force=False)
    assert compare.main(args) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["example"]  # no partial directory left
    assert {p.name for p in out.iterdir()} == {"table.md", "table.csv", "cost.png", "output_error.png",
                                               "trajectories.png", "meta.json", MANIFEST}
    rows = {r["case"]: r for r in csv.DictReader((out / "table.csv").open())}
    assert len(rows) == len(compare.EXPERIMENTS["example"].cases)
    fc, plain = float(rows["FC"]["final_cost"]), float(rows["RC autoencoder (paper)"]["final_cost"])
    # FC converges to rounding; the paper's plain autoencoder at least as well as the paper's own (its
    # highest final cost over 200 tasks, 4.38e-9: the retrained model has no D(E(0)) floor above that)
    assert fc <= 1e-15 and plain <= 4.4e-9
    assert all(float(r["final_cost"]) <= 4.4e-9 for r in rows.values())
    assert int(rows["RC autoencoder (paper), float16"]["bytes_per_message"]) == 20


def _airtime_load(codec: dict, capacity_kbps: float, n: int, iterations: int, dt: float) -> float:
    """Fraction of the medium's time the candidates need: copies/s x airtime of one copy."""
    cs = CodecSettings(**codec)
    c = make_codec(cs.model_copy(update={"model": str(model_path(cs))}) if model_path(cs) else cs, 20, Bounds())
    msg = Candidate(sender=0, k=0, p=0, codec=c.wire_id, model=c.fingerprint, code=bytes(c.payload_bytes))
    prof = network._medium(capacity_kbps)
    wire = wire_bytes(payload_size(msg), True, prof["mac_overhead_bytes"])
    air = wire * 8 / (capacity_kbps * 1e3) + prof["shared_medium"]["airtime_overhead_us"] * 1e-6
    return n * (n - 1) * iterations / dt * air


@pytest.mark.slow
def test_a_saturated_medium_starves_full_communication_but_not_the_autoencoder():
    base = yaml.safe_load(PAPER.read_text())
    base.update(duration_s=20.0, plant={"model": "exact_unicycle"})
    capacity = 270.0  # kbit/s: chosen from the analytic loads below
    fc_load = _airtime_load(network.CODECS["FC"]["codec"], capacity, 2, 10, 0.25)
    rc_load = _airtime_load(network.CODECS["RC"]["codec"], capacity, 2, 10, 0.25)
    assert fc_load > 1.2 and rc_load < 0.75  # the premise: FC cannot fit, RC can
    received = {}
    for codec in ("FC", "RC"):
        doc = network._doc(base, codec, 10, "no-wait", network._medium(capacity))
        received[codec] = run_one((codec, doc)).summary["received_fraction"]
    assert received["FC"] < 0.5 and received["RC"] > 0.95
