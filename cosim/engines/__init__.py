"""Engines run a scenario: ``inproc`` (one process, in-memory bus) and ``dds`` (processes)."""
