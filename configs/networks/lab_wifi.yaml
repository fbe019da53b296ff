# 2.4 GHz 802.11n (20 MHz) in a quiet lab, all hosts on one access point.
# Loss ~1 %: the paper's Raspberry Pi runs received 98.6-99.8 % of the messages (section 5.3).
name: lab_wifi
delay_ms: 2.0            # one-way, through the access point
jitter_ms: 1.0           # uniform ±1 ms
loss: {model: bernoulli, rate: 0.01}
shared_medium:           # one half-duplex channel for everybody
  capacity_kbps: 30000   # effective MAC throughput of a 72 Mbit/s PHY
  # per packet: DIFS 28 µs + mean backoff 7.5 x 9 µs + HT preamble 36 µs + SIFS 10 µs + ACK 32 µs
  airtime_overhead_us: 174
  multicast: false       # DDS sends one unicast copy per reader (AllowMulticast false)
queue_packets: 100       # interface queue
mac_overhead_bytes: 38   # QoS MAC header 26 + FCS 4 + LLC/SNAP 8
