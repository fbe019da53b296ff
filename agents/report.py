"""What one agent reports at the end of a run: one entry of ``summary.json`` ``agents``.

Both engines build it with :func:`agent_report` from the same objects (the
agent's message counters, its policy's, its optimizer's and, where the agent
ran its process loop, the loop's); the DDS agent process adds what only a
process has (:class:`ProcessFields`) and publishes it as JSON, which is why the
report is a typed dictionary rather than an object.
"""

from __future__ import annotations

from typing import Optional, TypedDict

import numpy as np

from agents.agent import Agent
from agents.policies import Policy


class AgentReport(TypedDict, total=False):
    """Counters of one agent over a run (keys of ``summary.json`` ``agents[i]``)."""

    robot: int
    sent: int  # candidates proposed (re-sends not counted)
    expected: int  # (step, iteration, peer) messages this agent awaited
    received: int  # ... of which the awaited one itself arrived in time
    received_fraction: float  # received / expected
    newer_used: int  # ... a newer one of the same step was used instead (paper 5.3)
    stale_used: int  # ... an older, not yet used one was used
    missing: int  # ... nothing new: that peer's step was taken as zero
    rejected: int  # samples the gate refused (agents.gate), all reasons
    rejected_by: dict  # reason -> count (malformed, unknown_sender, implausible_step, replay, codec, ...)
    duplicates: int  # identical copies of an admitted candidate (re-sends)
    resends: int  # re-sends of the own candidate while waiting (wait policy)
    deadline_misses: int  # iterations that ended without every awaited message (no-wait)
    late_discarded: int  # samples of an earlier step that arrived after it ended
    armijo_failures: int  # iterations whose line search found no sufficient decrease
    unresolved: int  # iterations whose search stopped: no decrease resolvable above J's rounding
    eliminations: int  # directions removed by the convex-like check (eq. 19-20)
    # the process loop (agents.process.AgentLoop)
    steps_run: int
    skipped_steps: int  # realtime: steps superseded before the agent got to them
    input_resends: int
    candidate_resends: int
    pose_wait_s: float
    rejected_poses: dict  # reason -> count
    wall_time_s: float
    round_ms_mean: float  # per iteration: publish -> inbox complete or deadline
    round_ms_p50: float
    round_ms_p95: float


class ProcessFields(TypedDict, total=False):
    """What a DDS agent process adds to its report."""

    error: Optional[str]  # why the process failed (None: it did not)
    stopped: Optional[str]  # the STOP reason it saw
    ready_s: Optional[float]  # start-up: seconds until its endpoints matched
    process_wall_time_s: float
    cpu_s: float
    payload_bytes: int  # bytes of one code on the wire
    published: dict  # topic -> samples written (re-sends included)
    host: str
    pid: int


def agent_report(agent: Agent, policy: Policy, loop_stats: Optional[object] = None) -> AgentReport:
    """The report of ``agent`` run with ``policy`` (and, if it ran one, its process loop's statistics)."""
    m, o, ps = agent.stats, agent.opt.stats, policy.stats
    out = AgentReport(
        robot=agent.i, sent=m.sent, expected=m.expected, received=m.received,
        received_fraction=m.received_fraction, newer_used=m.newer, stale_used=m.stale, missing=m.missing,
        rejected=sum(agent.gate.rejected.values()), rejected_by=dict(agent.gate.rejected),
        duplicates=agent.gate.duplicates, resends=ps.resends, deadline_misses=ps.deadline_misses, late_discarded=ps.late,
        armijo_failures=o.armijo_failures, unresolved=o.unresolved, eliminations=o.eliminations,
    )
    if loop_stats is not None:
        out.update(_loop_fields(loop_stats))
    return out


def _loop_fields(st) -> AgentReport:
    r = np.array(st.round_s) if st.round_s else np.zeros(1)
    return AgentReport(
        steps_run=st.steps, skipped_steps=st.skipped_steps, input_resends=st.input_resends,
        candidate_resends=st.candidate_resends, pose_wait_s=st.pose_wait_s,
        rejected_poses=dict(st.rejected_poses), wall_time_s=st.wall_time_s,
        round_ms_mean=float(1e3 * r.mean()), round_ms_p50=float(1e3 * np.percentile(r, 50)),
        round_ms_p95=float(1e3 * np.percentile(r, 95)),
    )
