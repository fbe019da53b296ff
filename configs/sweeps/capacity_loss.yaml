# Capacity x loss (docs/sweeps.md): four robots parallel parking, not waiting, FC, RC and RC float16 at
# p̄ = 3 and 10. The candidates share one half-duplex medium of capacity C (as in capacity.yaml) and are
# lost independently with probability q on top of what the medium drops; poses and inputs are untouched.
# Heatmaps: `dmpc sweep plot results/sweeps/capacity_loss --x network.shared_medium.capacity_kbps
#            --y network.loss.rate --metric success` (and received_fraction, final_cost).
name: capacity_loss
base: parallel_parking_4
set:
  policy.name: no-wait
  network: {name: medium_loss, delay_ms: 2.0, queue_packets: 100, mac_overhead_bytes: 38, topics: [candidate],
            shared_medium: {capacity_kbps: 1000, airtime_overhead_us: 100.0}, loss: {model: bernoulli, rate: 0.0}}
grid:
  codec:
    FC: {codec.name: identity}
    RC: {codec.name: autoencoder}
    RC float16: {codec.name: autoencoder, codec.dtype: float16}
  controller.iterations: [3, 10]
  network.shared_medium.capacity_kbps: [500, 1000, 2000, 4000, 8000]
  network.loss.rate: [0.0, 0.1, 0.2, 0.3]
