"""The in-process engine: all agents and the plant in one process, lock-step.

Per step k (docs/architecture.md, data flow): z(k) to every agent; p̄ iterations in which
every agent proposes, the bus fans the candidates out and every agent's policy
gathers its inbox; then every agent's applied input; the plant steps by δt.
The agents are the same :class:`agents.agent.Agent` objects the DDS agent
process runs, with the same policies, so both engines give the same numbers.

Time: with a network profile, candidates travel through the emulated links on
virtual clocks (:mod:`netem.bus`). Computing takes no virtual time; waiting for
messages does. Step k starts at max(k·δt, the latest agent clock) — the
simulator waits for every input, as in the paper's experiments — so
``emulated_runtime_s`` in the summary exceeds T when waiting overran δt. Poses
and inputs are delivered instantly (only candidates are emulated here).
"""

from __future__ import annotations

import time
from typing import Callable, Optional

from agents.policies import CommunicationTimeout, make_policy
from agents.report import agent_report
from cosim.config import Scenario
from cosim.plants import PlantError, make_plant
from cosim.record import RunRecord
from cosim.wiring import initial_poses, make_agent
from netem.bus import InMemoryBus
from netem.messages import Candidate

Progress = Callable[[int], None]
Tap = Callable[[Candidate], None]


def run_inproc(s: Scenario, progress: Optional[Progress] = None, tap: Optional[Tap] = None) -> RunRecord:
    """Run scenario ``s``; a failure or Ctrl-C ends it early with ``record.error`` set.

    ``progress(k)`` is called after each step; ``tap(msg)`` sees every candidate
    message as published (the training-data recorder).
    """
    n, c = s.n, s.controller
    rec = RunRecord.empty(s)
    agents = [make_agent(s, i) for i in range(n)]
    policies = [make_policy(s.policy, c) for _ in range(n)]
    waiting = s.policy.name == "wait" and s.network.can_lose
    repeat_s = s.policy.resend_ms / 1000.0 if waiting else None
    bus = InMemoryBus(s.network, s.seed, repeat_s, int(s.policy.max_wait_s / repeat_s) if waiting else 0)
    endpoints = [bus.endpoint(i) for i in range(n)]
    inboxes: list[dict] = [{} for _ in range(n)]
    peers = [[j for j in range(n) if j != i] for i in range(n)]
    rec.payload_bytes_per_message = agents[0].codec.payload_bytes
    plant = make_plant(s.plant, initial_poses(s), c.dt)
    t0 = time.perf_counter()
    try:
        z = plant.reset()
        rec.poses[0] = z
        for k in range(s.steps):
            # the simulator steps once every input is in, and not before k·δt (virtual time)
            t_step = max([k * c.dt] + [ep.now() for ep in endpoints])
            for a, ep in zip(agents, endpoints):
                ep.advance_to(t_step)
                a.start_step(k, z)
            for p in range(c.iterations):
                msgs = [a.propose(p) for a in agents]
                if tap:
                    for m in msgs:
                        tap(m)
                for ep, m in zip(endpoints, msgs):
                    ep.publish(m)
                for i, a in enumerate(agents):
                    ep = endpoints[i]
                    policies[i].gather(k, p, peers[i], inboxes[i], ep,
                                       resend=lambda ep=ep, m=msgs[i]: ep.publish(m), started=ep.now())
                    a.receive(p, inboxes[i])
            inputs = [a.finish_step() for a in agents]
            rec.inputs[k] = [(m.v, m.omega) for m in inputs]
            rec.costs[k] = [m.cost for m in inputs]
            z = plant.step(k, rec.inputs[k])
            rec.poses[k + 1] = z
            rec.steps_done = k + 1
            if progress:
                progress(k + 1)
    except (PlantError, CommunicationTimeout) as err:
        rec.error = f"{type(err).__name__}: {err}"
    except KeyboardInterrupt:
        rec.error = "interrupted"
    finally:
        plant.close()
        rec.wall_time_s = time.perf_counter() - t0
    # virtual time the run would have taken with zero compute time (longer than T when
    # waiting for messages made steps overrun δt; meaningful with a network profile)
    rec.emulated_runtime_s = max([rec.steps_done * c.dt] + [ep.now() for ep in endpoints])
    rec.agents = [agent_report(a, pol) for a, pol in zip(agents, policies)]
    for report, ep in zip(rec.agents, endpoints):
        report["resends"] += ep.repeats
    return rec

