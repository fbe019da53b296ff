"""The simulator process's loop: the plant, poses out, applied inputs in.

Per step k (docs/architecture.md, data flow; paper section 4: "the simulator integrates
the system dynamics with the applied input using a zero-order hold ... and
publishes the new poses")::

    publish z(k) of every robot
    collect u_i(k|k) of every robot
        lockstep:  until all are in (bounded by ``input_timeout_s``: a timeout fails the run)
        realtime:  until the tick t0 + (k+1)·τ; a robot whose input is missing keeps
                   its previous one (zero-order hold, as a motor controller would), counted
    z(k+1) = plant.step(k, u(k))

The tick τ of a paced run is δt on its clock, or δt / ``realtime_factor``: a
realtime-wait run at factor 4 takes a quarter of T of wall clock on dds.

What a robot whose input stops coming means is the scenario's ``faults`` section
(:class:`FaultSettings`, docs/configuration.md): ``on_lost_robot: stop`` fails the
run (lockstep: after ``input_timeout_s``; realtime: once its input was held for
``hold_s``), ``carry_on`` holds its last input for ``hold_s`` and then stops the
robot (v = ω = 0), until it is heard again (a restarted agent rejoins). Lockstep
holds by waiting: at most ``hold_s`` of wall clock per step for it, then the robot
is lost and no step waits for it any more. Every held or stopped input is
counted per robot, each loss and rejoin is an event in :attr:`SimResult.faults`.

While it waits, the simulator re-sends the poses (with exponential back-off) if
the emulated network may lose them. :meth:`Simulator.run` is a loop in the sense
of :mod:`netem.io` (it yields ``Send("pose", ...)`` and ``Receive("input", ...)``),
so the DDS simulator process and the in-process engine run this same code;
whatever the driver throws in when the run is stopped passes through, with the
result so far kept in :attr:`Simulator.result`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from cosim.plants import Plant
from dmpc.errors import RunError
from netem.io import Clock, Loop, Receive, Send
from netem.messages import Input, Pose

#: lockstep: a step as soon as every input is in (as fast as the agents go);
#: realtime: one step per δt on the clock, a late robot keeps its previous input;
#: realtime-wait: at least δt per step and never before every input is in (the paper's simulator)
Pacing = Literal["lockstep", "realtime", "realtime-wait"]


class InputTimeout(RunError, TimeoutError):
    """Lockstep: not every robot's input of step k arrived within the bound."""


class RobotLost(RunError):
    """A robot's input stopped coming and ``faults.on_lost_robot`` is ``stop``."""


class RuntimeLimit(RunError):
    """The run's clock reached the scenario's ``max_runtime_s`` before its last step."""


class FaultSettings(BaseModel):
    """``faults:`` what the simulator does when a robot's controller stops answering (a dead or frozen agent)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    on_lost_robot: Literal["stop", "carry_on"] = Field(
        "stop", description="stop: the run fails (the lock-step simulation); carry_on: the formation goes on, "
                            "the lost robot holds its last input for hold_s, then stops (v = ω = 0)")
    hold_s: float = Field(2.0, gt=0.0, le=3600.0, description="how long a silent robot's last input is held, s "
                                                              "(lockstep: wall clock waited per step; realtime: "
                                                              "simulated time)")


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
    rejected_inputs: dict = field(default_factory=dict)  # reason -> count (unknown_robot, non_finite, ...)
    end_time: float = 0.0  # the driver's clock when the last step was done (the run's runtime on inproc)
    step_wall_s: list[float] = field(default_factory=list)
    held_inputs: list[int] = field(default_factory=list)  # per robot: steps whose input was held or stopped
    faults: list[dict] = field(default_factory=list)  # events: {"event": "lost"|"rejoined", "robot", "k", "t_s"}

    @classmethod
    def empty(cls, steps: int, n: int) -> "SimResult":
        nan = np.nan
        return cls(np.full((steps + 1, n, 3), nan), np.full((steps, n, 2), nan), np.full((steps, n), nan),
                   held_inputs=[0] * n)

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
            "rejected_inputs": dict(self.rejected_inputs),
            "held_inputs": list(self.held_inputs),
            "faults": list(self.faults),
            "poses": self.poses[: kk + 1].tolist(),
            "inputs": self.inputs[:kk].tolist(),
            "costs": self.costs[:kk].tolist(),
        }


class Simulator:
    """Steps ``plant`` with the inputs that arrive (one δt per step), on the driver's clock ``now``."""

    def __init__(self, plant: Plant, now: Clock, *, n: int, steps: int, dt: float,
                 pacing: Pacing, input_timeout_s: float,
                 pose_resend_s: Optional[float] = None, on_step: Optional[Callable[[int], None]] = None,
                 input_bounds: Optional[tuple[np.ndarray, np.ndarray]] = None,
                 faults: Optional[FaultSettings] = None, max_runtime_s: Optional[float] = None,
                 tick_s: Optional[float] = None):
        """``input_bounds``: (lower, upper) of (v, ω); an input outside them, or not finite, or of an
        unknown robot, is refused and counted (no controller of the run can have sent it).
        ``faults``: what a robot whose input stops coming means (default: the run fails).
        ``max_runtime_s``: the run stops (:class:`RuntimeLimit`) when its clock reaches it (None: never).
        ``tick_s``: the clock time of a paced step (default δt; δt / realtime_factor of the scenario)."""
        self.plant, self.now = plant, now
        self.faults = faults or FaultSettings()
        self.carry_on = self.faults.on_lost_robot == "carry_on"
        self._lost: set[int] = set()  # robots stopped for silence, not waited for until heard again
        self._silent = [0] * n  # consecutive steps without the robot's input
        self.input_bounds = input_bounds
        self.n, self.steps, self.dt, self.pacing = n, steps, dt, pacing
        self.tick_s = tick_s or dt
        self.input_timeout_s, self.pose_resend_s = input_timeout_s, pose_resend_s
        self.on_step = on_step
        self.max_runtime_s = max_runtime_s
        self._limit_at = float("inf")  # the clock's time of max_runtime_s, once the run started
        self.result = SimResult.empty(steps, n)

    def _publish(self, k: int, z: np.ndarray) -> Loop:
        for i in range(self.n):
            yield Send("pose", Pose(robot=i, k=k, x=float(z[i, 0]), y=float(z[i, 1]), theta=float(z[i, 2])))

    def run(self) -> Loop:
        res, now, n = self.result, self.now, self.n
        t_wall = time.perf_counter()
        try:
            z = self.plant.reset()
            res.poses[0] = z
            hold = np.zeros((n, 2))
            t0 = now()
            if self.max_runtime_s is not None:
                self._limit_at = t0 + self.max_runtime_s
            for k in range(self.steps):
                t_step = now()
                yield from self._publish(k, z)
                got = yield from self._collect(k, t0)
                if self.pacing == "realtime-wait":
                    yield from self._hold(k, t_step + self.tick_s)
                u = hold.copy()
                for i in range(n):
                    m = got.get(i)
                    if m is None:
                        u[i] = self._miss(k, i, hold[i])
                        continue
                    self._silent[i] = 0
                    u[i] = (m.v, m.omega)
                    res.costs[k, i] = m.cost
                hold = u
                res.inputs[k] = u
                z = self.plant.step(k, u)
                res.poses[k + 1] = z
                res.steps_done = k + 1
                res.step_wall_s.append(now() - t_step)
                res.end_time = now()
                if self.on_step:
                    self.on_step(k + 1)
            yield from self._publish(self.steps, z)  # z(K), for the recorder and outside observers
        finally:
            res.wall_time_s = time.perf_counter() - t_wall

    def _miss(self, k: int, i: int, last: np.ndarray) -> np.ndarray:
        """Robot i's input of step k is missing: hold ``last`` for ``hold_s``, then the robot is lost."""
        res = self.result
        res.input_misses += 1
        res.held_inputs[i] += 1
        self._silent[i] += 1
        realtime = self.pacing == "realtime"
        limit = max(1, math.ceil(self.faults.hold_s / self.tick_s - 1e-9)) if realtime else 1
        if i not in self._lost and self._silent[i] >= limit:
            if not self.carry_on:
                raise RobotLost(f"simulator: robot {i} lost at step {k}: no input for {self.faults.hold_s:g} s "
                                "(faults.on_lost_robot: stop)")
            self._lost.add(i)
            res.faults.append({"event": "lost", "robot": i, "k": k, "t_s": k * self.dt})
        return np.zeros(2) if i in self._lost else last

    def _heard(self, k: int, i: int) -> None:
        """An input of robot i arrived while step k was collected: a lost robot rejoins."""
        self._silent[i] = 0
        if i in self._lost:
            self._lost.discard(i)
            self.result.faults.append({"event": "rejoined", "robot": i, "k": k, "t_s": k * self.dt})

    def refuse(self, m: Input, k: int) -> Optional[str]:
        """Why an input cannot be one of the run's controllers' (None: it can)."""
        if type(m) is not Input:
            return "malformed"
        if not 0 <= m.robot < self.n:
            return "unknown_robot"
        if m.k > k:
            return "implausible_step"
        if not (math.isfinite(m.v) and math.isfinite(m.omega)):
            return "non_finite"
        if self.input_bounds is not None:
            lo, hi = self.input_bounds
            if not (lo[0] - 1e-9 <= m.v <= hi[0] + 1e-9 and lo[1] - 1e-9 <= m.omega <= hi[1] + 1e-9):
                return "out_of_bounds"
        return None

    def _hold(self, k: int, until: float) -> Loop:
        """Let the clock reach ``until`` (the step's δt), discarding inputs of step k and before."""
        while (t := self.now()) < until:
            for m in (yield Receive("input", until - t)):
                if m.k < k:
                    self.result.late_inputs += 1

    def _collect(self, k: int, t0: float) -> Loop:
        """The inputs of step k (robot -> Input), as the pacing decides."""
        n, res = self.n, self.result
        t = self.now()
        realtime = self.pacing == "realtime"
        bound = self.faults.hold_s if self.carry_on else self.input_timeout_s
        deadline = min(t0 + (k + 1) * self.tick_s if realtime else t + bound, self._limit_at)
        resend = self.pose_resend_s
        next_resend = t + resend if resend else float("inf")
        got: dict[int, Input] = {}
        while True:
            wait = max(0.0, min(deadline, next_resend) - t)
            if all(i in got or i in self._lost for i in range(n)):
                if not realtime:
                    return got
                next_resend, wait = float("inf"), max(0.0, deadline - t)  # hold the tick
            for m in (yield Receive("input", wait)):
                reason = self.refuse(m, k)
                if reason is not None:
                    res.rejected_inputs[reason] = res.rejected_inputs.get(reason, 0) + 1
                    continue
                self._heard(k, m.robot)
                if m.k == k:
                    first = got.setdefault(m.robot, m)
                    if (first.v, first.omega) != (m.v, m.omega):
                        res.rejected_inputs["conflict"] = res.rejected_inputs.get("conflict", 0) + 1
                elif m.k < k:
                    res.late_inputs += 1
            t = self.now()
            if t >= self._limit_at:
                res.end_time = t
                raise RuntimeLimit(f"simulator: the run's clock reached max_runtime_s={self.max_runtime_s:g} s "
                                   f"at step {k} of {self.steps} ({len(got)} of {n} inputs of it in)")
            if t >= deadline:
                if realtime or self.carry_on:  # the missing ones are held (and lost, see _miss)
                    return got
                if len(got) < n:
                    missing = [i for i in range(n) if i not in got]
                    raise InputTimeout(f"simulator: no input of step {k} from robots {missing} "
                                       f"within {self.input_timeout_s:g} s")
                return got
            if t >= next_resend:
                yield from self._publish(k, res.poses[k])
                res.pose_resends += 1
                resend = min(2 * resend, 4 * self.pose_resend_s)  # back off, to at most 4 R
                next_resend = t + resend
