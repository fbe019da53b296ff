# Every message size the shipped codecs offer, on every shipped network profile (docs/sweeps.md):
# the paper example (N = 2), not waiting, T = 60 s (its full communication is at J ~ 1e-16 by 40 s). `dmpc codec pick --sweep results/sweeps/codec_pick
# --network lab_wifi --policy no-wait --target 1e-8` names the smallest message that meets the target.
name: codec_pick
base: paper_example_n2
set:
  policy.name: no-wait
  duration_s: 60
grid:
  network: [ideal, lab_wifi, congested_wifi, bernoulli_10]
  codec:
    identity float64: {codec.name: identity}
    identity float16: {codec.name: identity, codec.dtype: float16}
    uniform 4-bit: {codec.name: quantize, codec.bits: 4}
    autoencoder float16: {codec.name: autoencoder, codec.dtype: float16}
    autoencoder (paper) float16: {codec.name: autoencoder, codec.model: autoencoder_paper, codec.dtype: float16}
    PCA 5 float16: {codec.name: pca, codec.code_length: 5, codec.dtype: float16}
