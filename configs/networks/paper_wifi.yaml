# The paper's embedded-hardware network (section 5.3), from physical parameters only: four Raspberry
# Pi 5 and the simulator's PC on one 2.4 GHz Wi-Fi router in a building "with typically many wireless
# devices of staff and students present", LCM over UDP multicast. One profile for all eight rows of
# tables 3 and 4; nothing here is fitted to a row (docs/channel-model.md, `dmpc experiment embedded`).
name: paper_wifi
shared_medium:
  model: wifi
  # Raspberry Pi 5: Infineon CYW43455, 802.11b/g/n/ac; at 2.4 GHz it is an 802.11n (HT) station,
  # 20 MHz, one spatial stream (Raspberry Pi 5 product brief; IEEE 802.11-2016 Clause 19)
  standard: n
  # MCS 7 with the 800 ns guard interval, the top HT rate of one stream at 20 MHz (Table 19-27):
  # robots a metre from the router; rate adaptation is not modelled, so the link keeps it
  data_rate_mbps: 65.0
  short_gi: false
  # group-addressed frames go at a BSS basic rate (IEEE 802.11-2016 10.6.6.2); a 2.4 GHz router in its
  # default b/g/n mixed mode has the DSSS rates 1, 2, 5.5, 11 Mbit/s as basic rates and sends multicast
  # at the lowest, 1 Mbit/s (RFC 9119, section 3.1.1) with the long preamble (16.2.2.2)
  basic_rate_mbps: 1.0
  short_preamble: false
  short_slot: true      # every station of this BSS is HT: the 9 µs slot (Table 19-25)
  qos: true             # an HT station is a QoS station (10.2.1): QoS header, AIFS[AC_BE] (9.4.2.29)
  mode: infrastructure  # "the Wi-Fi router used for the experiments" (figure 8): every frame via the AP
  multicast: true       # LCM sends each message as one UDP multicast datagram (paper section 4)
  retry_limit: 7        # dot11ShortRetryLimit default (IEEE 802.11-2016 Annex C)
  # the crowded building: other stations on the same channel (three non-overlapping channels at
  # 2.4 GHz, 1/6/11) taking a share of the airtime in the "moderately congested" class of campus
  # measurements (Jardosh et al., IMC 2005: 30-84 % channel utilisation); bulk frames of one Ethernet MTU
  background_stations: 20
  background_load: 0.4
  background_frame_bytes: 1500
  frame_error_rate: 0.0  # short range, high SNR: losses come from collisions only (docs/channel-model.md)
queue_packets: 1000     # Linux default txqueuelen of a network interface (per station, and the AP)
