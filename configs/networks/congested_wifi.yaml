# The same Wi-Fi in a busy building (many staff and student devices on the channel):
# longer, more variable delays, bursty loss (Gilbert-Elliott) and a fifth of the airtime.
name: congested_wifi
delay_ms: 5.0
jitter_ms: 4.0
loss:
  model: gilbert_elliott
  p_good_bad: 0.02       # bursts start ...
  p_bad_good: 0.25       # ... and last 4 packets on average
  loss_good: 0.01
  loss_bad: 0.5          # stationary loss: 0.074 x 0.5 + 0.926 x 0.01 = 4.6 %
shared_medium:
  capacity_kbps: 6000    # what is left of the channel for us
  airtime_overhead_us: 400  # contention: longer backoff, retries
  multicast: false
queue_packets: 50
mac_overhead_bytes: 38
