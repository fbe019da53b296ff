"""Communication: DDS message types, transports and emulated network links.

Nothing here knows about MPC; agents and the simulator only exchange the
message types of :mod:`netem.messages` through a transport.
"""
