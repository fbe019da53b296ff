"""Codec cost per message: encode + decode of one candidate (H = 20, 40 values) in numpy.

Baseline, same run: the same autoencoder as a torch module (float64 and float32),
called on one message as an agent would (``torch.no_grad``, tensor in, tensor out).
Bar (issue 5): numpy encode + decode ≤ 20 µs per message. Also printed: the
wire path an agent runs (pack -> bytes -> unpack, float16), PCA and quantisation.

    .venv/bin/python benchmarks/bench_codec.py [--model configs/models/autoencoder.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from agents.codecs import AutoencoderCodec, PCACodec, UniformQuantizer
from cosim.resources import shipped

BAR_US = 20.0
LOWER = np.array([-0.4, -np.pi / 8])
UPPER = np.array([0.4, np.pi / 8])


def per_call_us(fn, items, repeats: int = 5) -> float:
    """Best of ``repeats`` passes over ``items`` (the least disturbed by the shared cores), µs per item."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for x in items:
            fn(x)
        best = min(best, (time.perf_counter() - t0) / len(items))
    return best * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="autoencoder card (default: the shipped one)")
    ap.add_argument("--pca", default=None, help="PCA card (default: the shipped one)")
    ap.add_argument("--messages", type=int, default=4000)
    args = ap.parse_args()
    args.model = args.model or shipped("model", "autoencoder", "--model")
    args.pca = args.pca or shipped("model", "pca", "--pca")

    import torch

    from training.mlp import TorchAutoencoder

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    msgs = [rng.uniform(LOWER, UPPER, (20, 2)) for _ in range(args.messages)]
    ae = AutoencoderCodec.from_file(args.model, 20, LOWER, UPPER, "float64")
    ae16 = AutoencoderCodec.from_file(args.model, 20, LOWER, UPPER, "float16")
    card = json.loads(ae.path.read_text())
    arrays = dict(np.load(ae.path.with_suffix(".npz")))
    rows: list[tuple[str, float]] = []

    numpy_us = per_call_us(lambda u: ae.decode(ae.encode(u)), msgs)
    rows.append(("autoencoder numpy encode+decode (float64)", numpy_us))
    rows.append(("autoencoder numpy pack+unpack, float16 wire (agent path)",
                 per_call_us(lambda u: ae16.unpack(ae16.wire_id, ae16.fingerprint, ae16.pack(u)), msgs)))
    for dtype in (torch.float64, torch.float32):
        tm = TorchAutoencoder.from_model(card, arrays, dtype=dtype).eval()
        tmsgs = [torch.from_numpy(u.reshape(-1)).to(dtype) for u in msgs]

        def call(t, tm=tm):
            with torch.no_grad():
                return tm.decode(tm.encode(t))

        rows.append((f"autoencoder torch module encode+decode ({str(dtype).split('.')[-1]}) [baseline]",
                     per_call_us(call, tmsgs)))
    pca = PCACodec.from_file(args.pca, 20, LOWER, UPPER, 10)
    rows.append(("PCA k=10 numpy encode+decode", per_call_us(lambda u: pca.decode(pca.encode(u)), msgs)))
    q = UniformQuantizer(20, LOWER, UPPER, 8)
    rows.append(("uniform 8-bit pack+unpack", per_call_us(lambda u: q.unpack(q.wire_id, q.fingerprint, q.pack(u)), msgs)))

    print(f"model {args.model} ({ae.id}), {args.messages} messages, best of 5 passes")
    for name, us in rows:
        print(f"  {name:<66s} {us:8.2f} µs/message")
    torch_us = rows[2][1]
    print(f"numpy is {torch_us / numpy_us:.1f}x faster than the torch module call (float64)")
    ok = numpy_us <= BAR_US
    print(f"bar: numpy encode+decode <= {BAR_US:.0f} µs per message: {numpy_us:.2f} µs -> {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
