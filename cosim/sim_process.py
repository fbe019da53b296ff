"""The simulator process's loop: the plant, poses out, applied inputs in.

Per step k (docs/architecture.md, data flow; paper section 4: "the simulator integrates
the system dynamics with the applied input using a zero-order hold ... and
publishes the new poses")::

    publish z(k) of every robot
    collect u_i(k|k) of every robot
        lockstep:  until all are in (bounded by ``input_timeout_s``: a timeout fails the run)
        realtime:  until the tick t0 + (k+1)·δt; a robot whose input is missing keeps
                   its previous one (zero-order hold, as a motor controller would), counted
    z(k+1) = plant.step(k, u(k))

While it waits, the simulator re-sends the poses (with exponential back-off) if
the emulated network may lose them. The transport is injected (:class:`SimLink`);
whatever it raises when the run is stopped passes through, with the result so
far kept in :attr:`Simulator.result`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal, Optional, Protocol

import numpy as np

from cosim.plants import Plant
from dmpc.errors import RunError
from netem.messages import Input, Pose


class InputTimeout(RunError, TimeoutError):
    """Lockstep: not every robot's input of step k arrived within the bound."""


class SimLink(Protocol):
    def publish_pose(self, msg: Pose) -> None: ...

    def poll_inputs(self, timeout_s: float) -> list[Input]: ...

    def now(self) -> float: ...


@dataclass
class SimResult:
    """Trajectory and counters of one simulator run (arrays pre-sized like RunRecord's)."""

    poses: np.ndarray  # (K+1, N, 3)
    inputs: np.ndarray  # (K, N, 2) as applied
    costs: np.ndarray  # (K, N): each agent's reported J (NaN where its input was missing)
    steps_done: int = 0
    wall_time_s: float = 0.0
    error: Optional[str] = None
    input_misses: int = 0  # realtime: (step, robot) pairs that held the previous input
    late_inputs: int = 0  # inputs of an earlier step that arrived after it was simulated
    pose_resends: int = 0
    step_wall_s: list[float] = field(default_factory=list)

    @classmethod
    def empty(cls, steps: int, n: int) -> "SimResult":
        nan = np.nan
        return cls(np.full((steps + 1, n, 3), nan), np.full((steps, n, 2), nan), np.full((steps, n), nan))

    def as_report(self) -> dict:
        """JSON-ready: arrays up to the steps done (floats round-trip exactly through JSON)."""
        kk = self.steps_done
        return {
            "steps_done": kk,
            "wall_time_s": self.wall_time_s,
            "error": self.error,
            "input_misses": self.input_misses,
            "late_inputs": self.late_inputs,
            "pose_resends": self.pose_resends,
            "poses": self.poses[: kk + 1].tolist(),
            "inputs": self.inputs[:kk].tolist(),
            "costs": self.costs[:kk].tolist(),
        }


class Simulator:
    """Steps ``plant`` with the inputs arriving over ``link`` (one δt per step)."""

    def __init__(self, plant: Plant, link: SimLink, *, n: int, steps: int, dt: float,
                 pacing: Literal["lockstep", "realtime"], input_timeout_s: float,
                 pose_resend_s: Optional[float] = None, on_step: Optional[Callable[[int], None]] = None):
        self.plant, self.link = plant, link
        self.n, self.steps, self.dt, self.pacing = n, steps, dt, pacing
        self.input_timeout_s, self.pose_resend_s = input_timeout_s, pose_resend_s
        self.on_step = on_step
        self.result = SimResult.empty(steps, n)

    def _publish(self, k: int, z: np.ndarray) -> None:
        for i in range(self.n):
            self.link.publish_pose(Pose(robot=i, k=k, x=float(z[i, 0]), y=float(z[i, 1]), theta=float(z[i, 2])))

    def run(self) -> None:
        res, link, n = self.result, self.link, self.n
        t_wall = time.perf_counter()
        try:
            z = self.plant.reset()
            res.poses[0] = z
            hold = np.zeros((n, 2))
            t0 = link.now()
            for k in range(self.steps):
                t_step = link.now()
                self._publish(k, z)
                got = self._collect(k, t0)
                u = hold.copy()
                for i in range(n):
                    m = got.get(i)
                    if m is None:
                        res.input_misses += 1
                        continue
                    u[i] = (m.v, m.omega)
                    res.costs[k, i] = m.cost
                hold = u
                res.inputs[k] = u
                z = self.plant.step(k, u)
                res.poses[k + 1] = z
                res.steps_done = k + 1
                res.step_wall_s.append(link.now() - t_step)
                if self.on_step:
                    self.on_step(k + 1)
            self._publish(self.steps, z)  # z(K), for the recorder and outside observers
        finally:
            res.wall_time_s = time.perf_counter() - t_wall

    def _collect(self, k: int, t0: float) -> dict[int, Input]:
        link, n, res = self.link, self.n, self.result
        now = link.now()
        realtime = self.pacing == "realtime"
        deadline = t0 + (k + 1) * self.dt if realtime else now + self.input_timeout_s
        resend = self.pose_resend_s
        next_resend = now + resend if resend else float("inf")
        got: dict[int, Input] = {}
        while True:
            wait = max(0.0, min(deadline, next_resend) - now)
            if len(got) == n:
                if not realtime:
                    return got
                next_resend, wait = float("inf"), max(0.0, deadline - now)  # hold the tick
            for m in link.poll_inputs(wait):
                if m.k == k and 0 <= m.robot < n:
                    got.setdefault(m.robot, m)
                elif m.k < k:
                    res.late_inputs += 1
            now = link.now()
            if now >= deadline:
                if realtime:
                    return got
                if len(got) < n:
                    missing = [i for i in range(n) if i not in got]
                    raise InputTimeout(f"simulator: no input of step {k} from robots {missing} "
                                       f"within {self.input_timeout_s:g} s")
                return got
            if now >= next_resend:
                self._publish(k, res.poses[k])
                res.pose_resends += 1
                resend = min(2 * resend, 4 * self.pose_resend_s)  # back off, to at most 4 R
                next_resend = now + resend
