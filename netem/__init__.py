"""Communication: DDS message types, transports and emulated network links.

Nothing here knows about MPC; agents and the simulator only exchange the
message types of :mod:`netem.messages` through a transport.

- :mod:`netem.messages` (+ ``messages.idl``): the DDS types, topic names, QoS.
- :mod:`netem.wire`: the fast CDR path of the data types.
- :mod:`netem.settings`: network profiles (``configs/networks/*.yaml``).
- :mod:`netem.links`: the pure link models (delay, jitter, loss, bandwidth, shared medium).
- :mod:`netem.delivery`: samples held until their delivery time.
- :mod:`netem.ddsconfig`: the Cyclone configuration (loopback, or a peer list) and domain ids.
- :mod:`netem.dds`: the DDS transport of every process, the handshake, stop and reports.
- :mod:`netem.bus`: the in-memory bus of the ``inproc`` engine (optionally with the links).
"""
