"""Who takes part in a run and who receives what: the roster of simulator, agents and recorders.

Node names (``sim``, ``agent3``, ``recorder0``) are the names the network model,
its per-link seeds and the reports use, on both engines.
"""

from __future__ import annotations

from dataclasses import dataclass

SIM, AGENT, RECORDER, LAUNCHER, MEDIUM = "sim", "agent", "recorder", "launcher", "medium"


def node_name(role: str, ident: int) -> str:
    """Name of a node in link seeds and the topology: ``sim``, ``agent3``, ``recorder0``."""
    return role if role in (SIM, MEDIUM) else f"{role}{ident}"


@dataclass(frozen=True)
class Roster:
    """Who takes part in a run: N agents, one simulator, ``recorders`` recorders."""

    agents: int
    recorders: int = 1

    def agent_names(self) -> list[str]:
        return [f"agent{i}" for i in range(self.agents)]

    def topology(self, topic: str, src: str) -> list[str]:
        """Receivers (network nodes) of a sample of ``topic`` sent by ``src``, in a fixed order."""
        if topic == "candidate":
            return [a for a in self.agent_names() if a != src]
        if topic == "pose":
            return self.agent_names()
        if topic == "input":
            return [SIM]
        return []

    @staticmethod
    def sender(topic: str, msg) -> str:
        """The node that sent a data sample (from its own fields)."""
        if topic == "candidate":
            return f"agent{msg.sender}"
        if topic == "input":
            return f"agent{msg.robot}"
        return SIM
