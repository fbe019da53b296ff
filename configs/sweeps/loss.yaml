# The loss sweep of `dmpc experiment network` (cosim/experiments/network.py, docs/sweeps.md):
# four robots parallel parking, p̄ = 3, not waiting, independent (Bernoulli) loss on every link and topic.
name: loss
base: parallel_parking_4
set:
  policy.name: no-wait
  controller.iterations: 3
  network: {name: bernoulli, loss: {model: bernoulli, rate: 0.0}}
grid:
  codec:
    FC: {codec.name: identity}
    RC: {codec.name: autoencoder}
  network.loss.rate: [0.0, 0.05, 0.1, 0.2, 0.3, 0.4]
