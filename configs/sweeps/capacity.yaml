# The capacity sweep of `dmpc experiment network` (cosim/experiments/network.py, docs/sweeps.md):
# four robots parallel parking, p̄ = 10, not waiting; the candidates share one half-duplex medium of
# capacity C (100 µs airtime overhead per packet, one unicast copy per receiver); poses and inputs
# travel on links of their own, so the sweep isolates what the candidates' size does.
name: capacity
base: parallel_parking_4
set:
  policy.name: no-wait
  controller.iterations: 10
  network: {name: medium, delay_ms: 2.0, queue_packets: 100, mac_overhead_bytes: 38, topics: [candidate],
            shared_medium: {capacity_kbps: 1000, airtime_overhead_us: 100.0}}
grid:
  codec:
    FC: {codec.name: identity}
    RC: {codec.name: autoencoder}
    RC float16: {codec.name: autoencoder, codec.dtype: float16}
    FC H=5: {codec.name: identity, controller.horizon: 5}
  network.shared_medium.capacity_kbps: [500, 1000, 1500, 2000, 3000, 4000, 8000]
