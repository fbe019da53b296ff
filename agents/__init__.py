"""Controller side: formation model and cost, the distributed optimizer, codecs, policies, agent.

Nothing in this package knows about FMUs or DDS; it imports only the message
types of :mod:`netem.messages`.
"""
