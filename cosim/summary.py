"""``summary.json``: the typed, machine-readable result of one run, built in one place.

:func:`summarise` turns a :class:`cosim.record.RunRecord` (whichever engine
made it) into a :class:`RunSummary`; nothing else assembles summary entries.
Engine-specific parts are sections that are ``None`` where they do not apply:
``emulated_runtime_s`` (inproc), ``dds``, ``recorder`` and ``faults`` (the dds engine).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional, TypedDict

import numpy as np

from agents.formation import FormationTask
from agents.report import AgentReport

if TYPE_CHECKING:
    from cosim.record import RunRecord

#: thresholds of ``time_to_cost_below``
COST_THRESHOLDS = (1e-4, 1e-8, 1e-12)


class RunSummary(TypedDict):
    """The keys of ``summary.json``."""

    scenario: str  # scenario name
    engine: str  # inproc or dds
    complete: bool  # every step ran, no error, every value finite
    error: Optional[str]  # why not complete
    steps: int  # control steps done
    sim_time_s: float  # steps · δt
    wall_time_s: float
    real_time_factor: Optional[float]  # sim_time_s / wall_time_s
    final_cost: Optional[float]  # J(z(K-1), u^[p̄](·|K-1)) as agent 0 sees it, unscaled
    final_cost_per_agent: list[Optional[float]]
    final_position_error_m: list[Optional[float]]  # per robot, distance to its goal position at the end
    final_heading_error_rad: list[Optional[float]]
    time_to_cost_below: dict[str, Optional[float]]  # threshold -> first t from which J stays below it
    messages_sent: int
    messages_expected: int
    messages_received: int
    received_fraction: Optional[float]  # received / expected over all agents (paper tables 3, 4)
    payload_bytes_per_message: int  # bytes of one code on the wire
    codec: str  # codec name
    agents: list[AgentReport]
    emulated_runtime_s: Optional[float]  # inproc: the virtual time the run took (> T when waiting overran δt)
    network: Optional[dict[str, Any]]  # the emulated network: per node and topic, packets, losses, latency
    integrity: dict[str, Any]  # samples refused at the boundaries by reason, and conflicting copies
    dds: Optional[dict[str, Any]]  # dds engine: domain, run id, pacing, start-up time, exit codes, simulator counts
    recorder: Optional[dict[str, Any]]  # dds engine: what the recorder captured against what was published
    faults: Optional[dict[str, Any]]  # dds engine: lost and rejoined robots, held inputs, processes that died


def summarise(rec: "RunRecord") -> RunSummary:
    """The summary of a run."""
    s = rec.scenario
    dt, kk = s.controller.dt, rec.steps_done
    goal = FormationTask.from_settings(s.formation).desired_poses()
    z_end = rec.poses[kk]
    cost0 = rec.costs[:kk, 0]
    total = {key: sum(a.get(key, 0) for a in rec.agents) for key in ("sent", "expected", "received")}
    return RunSummary(
        scenario=s.name,
        engine=s.engine,
        complete=rec.complete,
        error=rec.failure(),
        steps=kk,
        sim_time_s=kk * dt,
        wall_time_s=rec.wall_time_s,
        real_time_factor=(kk * dt / rec.wall_time_s) if rec.wall_time_s > 0 else None,
        final_cost=_num(cost0[-1]) if kk else None,
        final_cost_per_agent=[_num(c) for c in rec.costs[kk - 1]] if kk else [],
        final_position_error_m=[_num(e) for e in np.hypot(*(z_end[:, :2] - goal[:, :2]).T)],
        final_heading_error_rad=[_num(e) for e in np.abs(z_end[:, 2] - goal[:, 2])],
        time_to_cost_below={f"{th:g}": time_below(cost0, th, dt) for th in COST_THRESHOLDS},
        messages_sent=total["sent"],
        messages_expected=total["expected"],
        messages_received=total["received"],
        received_fraction=total["received"] / total["expected"] if total["expected"] else None,
        payload_bytes_per_message=rec.payload_bytes_per_message,
        codec=s.codec.name,
        agents=list(rec.agents),
        emulated_runtime_s=rec.emulated_runtime_s,
        network=rec.network,
        integrity=rec.integrity(),
        dds=rec.dds,
        recorder=rec.recorder,
        faults=rec.faults,
    )


def time_below(cost: np.ndarray, threshold: float, dt: float) -> Optional[float]:
    """First t = kδt from which the cost stays below ``threshold`` to the end; None if never."""
    above = np.flatnonzero(~(cost < threshold))
    if len(cost) == 0 or (len(above) and above[-1] == len(cost) - 1):
        return None
    return float((above[-1] + 1) * dt) if len(above) else 0.0


def _num(x: float) -> Optional[float]:
    return float(x) if np.isfinite(x) else None
