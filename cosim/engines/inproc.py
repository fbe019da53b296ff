"""The in-process engine: the agents' and the simulator's loops in one process, on one virtual clock.

The loops are the very ones the DDS processes run (:class:`agents.process.AgentLoop`,
:class:`cosim.sim_process.Simulator`), built by :mod:`cosim.wiring`; here a
:class:`netem.bus.VirtualBus` drives them as a discrete-event simulation through
the scenario's network (:class:`netem.network.Network`, the model the DDS
engine's medium relay runs). Computing takes no virtual time; waiting for
messages does, so the run's virtual duration (``emulated_runtime_s``) exceeds
T when waiting overran δt (paper tables 3 and 4). With an ideal network every
sample arrives the instant it is sent, and the engine reproduces the DDS engine's
lossless lock-step run bit for bit.
"""

from __future__ import annotations

import time
from typing import Callable, Optional

from agents.report import agent_report
from cosim.config import Scenario
from cosim.engines import lossless
from cosim.plants import make_plant
from cosim.record import RunRecord
from cosim.sim_process import SimResult
from cosim.wiring import initial_poses, make_agent_loop, make_simulator
from dmpc.errors import RunError
from netem.bus import VirtualBus, make_network
from netem.messages import Candidate
from netem.topology import Roster

Progress = Callable[[int], None]
Tap = Callable[[Candidate], None]


def run_inproc(s: Scenario, progress: Optional[Progress] = None, tap: Optional[Tap] = None) -> RunRecord:
    """Run scenario ``s``; a failure or Ctrl-C ends it early with ``record.error`` set.

    ``progress(k)`` is called after each step; ``tap(msg)`` sees every candidate
    message as it is sent (the training-data recorder). A lock-step run on an ideal
    network without a tap takes the lossless lock-step loop (:mod:`cosim.engines.lossless`,
    the same run bit for bit); should it leave the lossless case, it is run again
    event-driven from the start (``progress`` then counts from step 1 again).
    """
    if tap is None and lossless.applies(s):
        plant = make_plant(s.plant, initial_poses(s), s.controller.dt)
        loop = lossless.LosslessLoop(s, plant)
        rec = _run(lambda: loop.run(progress), plant, None, s)
        if rec is not None:
            return _record(rec, loop.sim.result, loop.agents, loop.policies, loop.loop_stats, None)
    return _run_event_driven(s, progress, tap)


def _run_event_driven(s: Scenario, progress: Optional[Progress], tap: Optional[Tap]) -> RunRecord:
    roster = Roster(s.n, recorders=0)
    network = None if s.network.is_ideal else make_network(s.network, s.seed, roster, s.controller.dt)
    bus = VirtualBus(roster, network)
    if tap is not None:
        bus.taps.append(lambda topic, src, msg: tap(msg) if topic == "candidate" else None)
    loops = [make_agent_loop(s, i, bus.clock) for i in range(s.n)]
    if s.n > 2:  # the N - 1 peers of a candidate decode its bytes once (with one peer: nothing to share)
        decoded: dict = {}  # this run's
        for lp in loops:
            lp.agent.gate.share_decoding(decoded)
    plant = make_plant(s.plant, initial_poses(s), s.controller.dt)
    sim = make_simulator(s, plant, bus.clock, on_step=progress)
    for i, lp in enumerate(loops):
        bus.spawn(f"agent{i}", lp.run())
    bus.spawn("sim", sim.run())
    rec = _run(lambda: bus.run("sim"), plant, network, s)
    return _record(rec, sim.result, [lp.agent for lp in loops], [lp.policy for lp in loops],
                   [lp.stats for lp in loops], network)


def _run(body: Callable[[], None], plant, network, s: Scenario) -> Optional[RunRecord]:
    """A fresh record after ``body()`` ran (its error or interruption in it); None if the lossless
    loop left the lossless case. The plant and the network are closed either way."""
    rec = RunRecord.empty(s)
    t0 = time.perf_counter()
    try:
        body()
    except lossless.NotLossless:
        return None
    except RunError as err:  # a plant failure, a communication or pose timeout, a deadlock
        rec.error = f"{type(err).__name__}: {err}"
    except KeyboardInterrupt:
        rec.error = "interrupted"
    finally:
        plant.close()
        if network is not None and hasattr(network, "close"):  # ns-3's simulator is one per process
            network.close()
        rec.wall_time_s = time.perf_counter() - t0
    return rec


def _record(rec: RunRecord, res: SimResult, agents: list, policies: list, loop_stats: list, network) -> RunRecord:
    rec.poses, rec.inputs, rec.costs, rec.steps_done = res.poses, res.inputs, res.costs, res.steps_done
    rec.emulated_runtime_s = res.end_time
    rec.rejected_inputs = dict(res.rejected_inputs)
    rec.agents = [agent_report(a, pol, st) for a, pol, st in zip(agents, policies, loop_stats)]
    rec.payload_bytes_per_message = agents[0].codec.payload_bytes
    rec.network = network.stats() if network is not None else None
    return rec
