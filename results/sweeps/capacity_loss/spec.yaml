name: capacity_loss
base: parallel_parking_4
set:
- policy.name=no-wait
- 'network={delay_ms: 2.0, loss: {model: bernoulli, rate: 0.0}, mac_overhead_bytes:
  38, name: medium_loss, queue_packets: 100, shared_medium: {airtime_overhead_us:
  100.0, capacity_kbps: 1000}, topics: [candidate]}'
grid:
  codec:
    FC:
      codec.name: identity
    RC:
      codec.name: autoencoder
    RC float16:
      codec.name: autoencoder
      codec.dtype: float16
  controller.iterations:
  - 3
  - 10
  network.shared_medium.capacity_kbps:
  - 500
  - 1000
  - 2000
  - 4000
  - 8000
  network.loss.rate:
  - 0.0
  - 0.1
  - 0.2
  - 0.3
repeat: 1
