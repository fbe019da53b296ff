"""Communication: message types, the emulated network, and the transports that carry messages.

Nothing here knows about MPC; agents and the simulator exchange the plain
messages of :mod:`netem.messages` through the requests of :mod:`netem.io`.

- :mod:`netem.messages`: the messages (plain dataclasses); :mod:`netem.dds_types` their
  DDS binding (+ ``messages.idl``); :mod:`netem.wire` their CDR bytes and sizes.
- :mod:`netem.io`: ``Send`` / ``Receive``, what a process loop yields to its driver.
- :mod:`netem.topology`: who takes part in a run and who receives what.
- :mod:`netem.settings`: network profiles (``configs/networks/*.yaml``), per-link overrides, events.
- :mod:`netem.links`: the pure link models (delay, jitter, loss, bandwidth, shared medium, windows).
- :mod:`netem.network`: one picture of the network of a run, which both engines drive.
- :mod:`netem.bus`: the in-process engine's virtual-time scheduler of every loop.
- :mod:`netem.ddsconfig`: the Cyclone configuration (loopback, or a peer list) and domain ids.
- :mod:`netem.dds`: the DDS transport of every process, the handshake, stop and reports.
- :mod:`netem.relay`: the medium relay, the DDS engine's one picture of an emulated network.
"""
