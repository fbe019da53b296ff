"""Message types exchanged by simulator, agents and recorder (mirrored in ``messages.idl``).

Every sample carries the time step ``k`` (and the iteration ``p`` for
candidates), never a wall-clock time, so engines and replays agree on order.
Samples are keyed by their sender: DDS keeps a history per key, so one
robot's round r+1 cannot overwrite another robot's round r.
"""

from __future__ import annotations

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import key
from cyclonedds.idl.types import float64, int32, sequence, uint8


@dataclass
class Pose(IdlStruct, typename="dmpc::Pose"):
    """Measured pose of one robot at the start of step k (simulator -> agents)."""

    robot: int32
    key("robot")
    k: int32
    x: float64
    y: float64
    theta: float64


@dataclass
class Candidate(IdlStruct, typename="dmpc::Candidate"):
    """Encoded candidate input trajectory u_i^[p+1] of one agent (agent -> agents)."""

    sender: int32
    key("sender")
    k: int32
    p: int32
    codec: str
    code: sequence[uint8]  # the code as raw bytes of the codec's wire dtype


@dataclass
class Input(IdlStruct, typename="dmpc::Input"):
    """Applied input u_i(k|k) and the agent's own view of J at step k (agent -> simulator)."""

    robot: int32
    key("robot")
    k: int32
    v: float64
    omega: float64
    cost: float64
