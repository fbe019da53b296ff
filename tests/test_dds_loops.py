"""The process loops of the dds engine (agent, simulator) over scripted links, without DDS."""

from __future__ import annotations

import numpy as np
import pytest

from agents.policies import make_policy
from agents.process import AgentLoop, PoseTimeout
from agents.settings import PolicySettings
from cosim.plants import ExactUnicyclePlant
from cosim.sim_process import InputTimeout, Simulator
from cosim.wiring import make_agent
from netem.messages import Input, Pose


class Clock:
    def __init__(self):
        self.t = 0.0

    def now(self) -> float:
        return self.t


class PoseScript(Clock):
    """An agent link whose poses arrive at scripted virtual times; records what it publishes."""

    def __init__(self, poses: list[tuple[float, Pose]]):
        super().__init__()
        self.poses = sorted(poses, key=lambda a: a[0])
        self.inputs, self.candidates = [], []

    def poll_poses(self, timeout_s: float) -> list[Pose]:
        due = [p for t, p in self.poses if t <= self.t]
        if not due:
            nxt = [t for t, _ in self.poses if t > self.t]
            self.t = nxt[0] if nxt and nxt[0] <= self.t + timeout_s else self.t + timeout_s
            due = [p for t, p in self.poses if t <= self.t]
        self.poses = [(t, p) for t, p in self.poses if t > self.t]
        return due

    def poll_candidates(self, timeout_s: float):
        self.t += timeout_s
        return []

    def publish_input(self, msg: Input) -> None:
        self.inputs.append((self.t, msg))

    def publish_candidate(self, msg) -> None:
        self.candidates.append((self.t, msg))


def pose(robot: int, k: int, x: float = 0.0) -> Pose:
    return Pose(robot=robot, k=k, x=x, y=0.0, theta=0.0)


def loop(paper_exact, link, **kw) -> AgentLoop:
    a = make_agent(paper_exact, 0)
    args = dict(steps=10, iterations=3, first_pose_timeout_s=1.0, pose_timeout_s=1.0, resend_s=None)
    args.update(kw)
    return AgentLoop(a, make_policy(paper_exact.policy, paper_exact.controller), link, **args)


def test_agent_takes_the_newest_complete_step_and_counts_the_skipped(paper_exact):
    link = PoseScript([(0.1, pose(0, 3)), (0.1, pose(1, 3)), (0.1, pose(0, 4)),  # step 4: robot 1 missing
                       (0.2, pose(0, 5, x=7.0)), (0.2, pose(1, 5))])
    lp = loop(paper_exact, link)
    link.t = 0.3
    k, z = lp._wait_poses(2)
    assert k == 5 and z[0, 0] == 7.0 and lp.stats.skipped_steps == 3


def test_pose_timeout_names_the_step_and_resends_back_off(paper_exact):
    link = PoseScript([(0.0, pose(0, 1))])
    lp = loop(paper_exact, link, resend_s=0.02, resend_input=True, resend_candidate=True)
    lp._last_input = Input(robot=0, k=0, v=0.0, omega=0.0, cost=0.0)
    lp._last_candidate = object()
    lp.stats.steps = 1  # past the first step: the ordinary bound
    with pytest.raises(PoseTimeout, match=r"step 1 within 1 s .*\{1: \[0\]\}"):
        lp._wait_poses(1)
    times = [t for t, _ in link.inputs]
    # 20 ms, then doubling up to 4 R = 80 ms: 0.02, 0.06, 0.14, 0.22, ...
    assert times[:4] == pytest.approx([0.02, 0.06, 0.14, 0.22])
    assert len(link.candidates) == len(link.inputs) == lp.stats.candidate_resends == lp.stats.input_resends


class InputScript(Clock):
    """A simulator link: each robot answers the poses of step k after a scripted delay (or never)."""

    def __init__(self, delay: dict[int, float], lost: set[tuple[int, int]] = frozenset()):
        super().__init__()
        self.delay, self.lost = delay, set(lost)
        self.pending: list[tuple[float, Input]] = []
        self.published: list[Pose] = []

    def publish_pose(self, msg: Pose) -> None:
        self.published.append(msg)
        if msg.robot == 0:
            for i, d in self.delay.items():
                if (msg.k, i) not in self.lost and not any(m.k == msg.k and m.robot == i for _, m in self.pending):
                    self.pending.append((self.t + d, Input(robot=i, k=msg.k, v=0.1, omega=0.0, cost=float(msg.k))))

    def poll_inputs(self, timeout_s: float) -> list[Input]:
        due = [m for t, m in self.pending if t <= self.t]
        if not due:
            nxt = sorted(t for t, _ in self.pending if t > self.t)
            self.t = nxt[0] if nxt and nxt[0] <= self.t + timeout_s else self.t + timeout_s
            due = [m for t, m in self.pending if t <= self.t]
        self.pending = [(t, m) for t, m in self.pending if t > self.t]
        return due


def sim(link, pacing: str, steps: int = 4, **kw) -> Simulator:
    plant = ExactUnicyclePlant(np.zeros((2, 3)), 0.25)
    return Simulator(plant, link, n=2, steps=steps, dt=0.25, pacing=pacing, input_timeout_s=1.0, **kw)


def test_lockstep_waits_for_every_input_and_times_out_naming_the_missing():
    link = InputScript({0: 0.01, 1: 0.05}, lost={(2, 1)})
    s = sim(link, "lockstep")
    with pytest.raises(InputTimeout, match=r"step 2 from robots \[1\] within 1 s"):
        s.run()
    assert s.result.steps_done == 2
    assert s.result.poses[1, 0, 0] == pytest.approx(0.025)  # v = 0.1 for δt
    assert s.result.costs[1].tolist() == [1.0, 1.0]


class FirstPosesLost(InputScript):
    """Robot 1 misses the poses of step 1 the first time they are published."""

    def publish_pose(self, msg: Pose) -> None:
        if msg.k == 1 and msg.robot == 0 and (1, 1) in self.lost and any(p.k == 1 for p in self.published):
            self.lost.discard((1, 1))  # the re-sent poses reach it
        super().publish_pose(msg)


def test_lockstep_pose_resends_recover_a_lost_input():
    link = FirstPosesLost({0: 0.01, 1: 0.01}, lost={(1, 1)})
    s = sim(link, "lockstep", pose_resend_s=0.02)
    s.run()
    assert s.result.steps_done == 4 and s.result.pose_resends == 1
    assert sum(1 for p in link.published if p.k == 1) == 4  # 2 robots, published twice


def test_realtime_holds_the_previous_input_of_a_robot_that_is_late():
    link = InputScript({0: 0.01, 1: 0.01}, lost={(2, 1)})
    s = sim(link, "realtime")
    s.run()
    r = s.result
    assert r.steps_done == 4 and r.input_misses == 1
    assert np.array_equal(r.inputs[2, 1], r.inputs[1, 1]) and np.isnan(r.costs[2, 1])
    assert link.t == pytest.approx(4 * 0.25)  # one δt of (virtual) wall clock per step


def test_after_the_last_step_the_agent_resends_its_input_until_stop(paper_exact):
    """The last input may be lost and the simulator waits for it: re-send until STOP comes."""
    link = PoseScript([(0.0, pose(0, 0)), (0.0, pose(1, 0))])
    no_wait = paper_exact.model_copy(update={"policy": PolicySettings(name="no-wait")})
    lp = loop(no_wait, link, steps=1, resend_s=0.02)  # no peer answers: iterations end on deadline
    lp.run()
    assert len(link.inputs) == 1

    t_done = link.t

    def wait_stop(timeout_s: float):  # STOP arrives 0.1 s after the last step
        link.t += timeout_s
        return "STOP" if link.t >= t_done + 0.1 else None

    assert lp.linger(wait_stop, bound_s=5.0) == "STOP"
    resent = link.inputs[1:]
    assert len(resent) >= 3 and all(m is link.inputs[0][1] for _, m in resent)
    assert lp.linger(lambda timeout_s: None, bound_s=0.0) is None  # bounded
