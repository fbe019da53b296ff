"""The process loops both engines run (agent, simulator), driven by a scripted clock, without DDS."""

from __future__ import annotations

import numpy as np
import pytest

from agents.policies import make_policy
from agents.process import AgentLoop, PoseTimeout
from agents.settings import PolicySettings
from cosim.plants import ExactUnicyclePlant
from cosim.sim_process import InputTimeout, RuntimeLimit, Simulator
from cosim.wiring import make_agent
from netem.messages import Command, CommandKind, Input, Pose
from tests.scripted import Script


def pose(robot: int, k: int, x: float = 0.0) -> Pose:
    return Pose(robot=robot, k=k, x=x, y=0.0, theta=0.0)


def loop(scenario, script: Script, **kw) -> AgentLoop:
    a = make_agent(scenario, 0)
    args = dict(steps=10, iterations=3, first_pose_timeout_s=1.0, pose_timeout_s=1.0, resend_s=None)
    args.update(kw)
    return AgentLoop(a, make_policy(scenario.policy, scenario.controller), script.now, **args)


def test_agent_takes_the_newest_complete_step_and_counts_the_skipped(paper_exact):
    src = Script({"pose": [(0.1, pose(0, 3)), (0.1, pose(1, 3)), (0.1, pose(0, 4)),  # step 4: robot 1 missing
                           (0.2, pose(0, 5, x=7.0)), (0.2, pose(1, 5))]})
    lp = loop(paper_exact, src)
    src.t = 0.3
    k, z = src.run(lp._wait_poses(2))
    assert k == 5 and z[0, 0] == 7.0 and lp.stats.skipped_steps == 3


def test_pose_timeout_names_the_step_and_resends_back_off(paper_exact):
    src = Script({"pose": [(0.0, pose(0, 1))]})
    lp = loop(paper_exact, src, resend_s=0.02, resend_input=True, resend_candidate=True)
    lp._last_input = Input(robot=0, k=0, v=0.0, omega=0.0, cost=0.0)
    lp._last_candidate = object()
    lp.stats.steps = 1  # past the first step: the ordinary bound
    with pytest.raises(PoseTimeout, match=r"step 1 within 1 s .*\{1: \[0\]\}"):
        src.run(lp._wait_poses(1))
    times = [t for t, _ in src.sent_on("input")]
    # 20 ms, then doubling up to 4 R = 80 ms: 0.02, 0.06, 0.14, 0.22, ...
    assert times[:4] == pytest.approx([0.02, 0.06, 0.14, 0.22])
    assert len(src.sent_on("candidate")) == len(times) == lp.stats.candidate_resends == lp.stats.input_resends


class Robots(Script):
    """The simulator's world: each robot answers the poses of step k after a scripted delay (or never)."""

    def __init__(self, delay: dict[int, float], lost: set[tuple[int, int]] = frozenset()):
        super().__init__()
        self.delay, self.lost = delay, set(lost)

    def on_send(self, topic: str, msg: Pose) -> None:
        if topic != "pose" or msg.robot != 0:
            return
        answered = {(m.k, m.robot) for _, m in self.arrivals.get("input", [])}
        for i, d in self.delay.items():
            if (msg.k, i) not in self.lost and (msg.k, i) not in answered:
                self.add("input", self.t + d, Input(robot=i, k=msg.k, v=0.1, omega=0.0, cost=float(msg.k)))


def sim(world: Script, pacing: str, steps: int = 4, **kw) -> Simulator:
    plant = ExactUnicyclePlant(np.zeros((2, 3)), 0.25)
    return Simulator(plant, world.now, n=2, steps=steps, dt=0.25, pacing=pacing, input_timeout_s=1.0, **kw)


def test_lockstep_waits_for_every_input_and_times_out_naming_the_missing():
    world = Robots({0: 0.01, 1: 0.05}, lost={(2, 1)})
    s = sim(world, "lockstep")
    with pytest.raises(InputTimeout, match=r"step 2 from robots \[1\] within 1 s"):
        world.run(s.run())
    assert s.result.steps_done == 2
    assert s.result.poses[1, 0, 0] == pytest.approx(0.025)  # v = 0.1 for δt
    assert s.result.costs[1].tolist() == [1.0, 1.0]
    assert s.result.end_time == pytest.approx(0.10)  # lock-step: as fast as the inputs come


class FirstPosesLost(Robots):
    """Robot 1 misses the poses of step 1 the first time they are sent."""

    def on_send(self, topic: str, msg: Pose) -> None:
        if topic == "pose" and msg.k == 1 and msg.robot == 0 and (1, 1) in self.lost \
                and sum(1 for _, tp, m in self.sent if tp == "pose" and m.k == 1) > 2:
            self.lost.discard((1, 1))  # the re-sent poses reach it
        super().on_send(topic, msg)


def test_lockstep_pose_resends_recover_a_lost_input():
    world = FirstPosesLost({0: 0.01, 1: 0.01}, lost={(1, 1)})
    s = sim(world, "lockstep", pose_resend_s=0.02)
    world.run(s.run())
    assert s.result.steps_done == 4 and s.result.pose_resends == 1
    assert sum(1 for _, m in world.sent_on("pose") if m.k == 1) == 4  # 2 robots, published twice


def test_realtime_holds_the_previous_input_of_a_robot_that_is_late():
    world = Robots({0: 0.01, 1: 0.01}, lost={(2, 1)})
    s = sim(world, "realtime")
    world.run(s.run())
    r = s.result
    assert r.steps_done == 4 and r.input_misses == 1
    assert np.array_equal(r.inputs[2, 1], r.inputs[1, 1]) and np.isnan(r.costs[2, 1])
    assert world.t == pytest.approx(4 * 0.25)  # one δt of (virtual) time per step


def test_realtime_wait_takes_at_least_dt_per_step_and_never_moves_without_every_input():
    """The paper's simulator: a step that waited longer than δt for its inputs stretches the run."""
    world = Robots({0: 0.01, 1: 0.01})
    s = sim(world, "realtime-wait")
    world.run(s.run())
    assert s.result.end_time == pytest.approx(4 * 0.25) and s.result.input_misses == 0
    slow = Robots({0: 0.01, 1: 0.4})  # robot 1 needs 0.4 s > δt every step
    s2 = sim(slow, "realtime-wait")
    slow.run(s2.run())
    assert s2.result.end_time == pytest.approx(4 * 0.4) and s2.result.input_misses == 0
    assert np.array_equal(s2.result.poses, s.result.poses)  # the same inputs: the same trajectory


def test_a_paced_run_ticks_every_dt_over_the_realtime_factor_and_its_steps_stay_dt():
    """realtime_factor 4: a tick of δt/4 on the clock; the plant still steps δt, the trajectory is the same."""
    base = Robots({0: 0.01, 1: 0.01})
    s = sim(base, "realtime-wait")
    base.run(s.run())
    fast = Robots({0: 0.01, 1: 0.01})
    s4 = sim(fast, "realtime-wait", tick_s=0.25 / 4)
    fast.run(s4.run())
    assert s4.result.end_time == pytest.approx(4 * 0.0625) and s4.result.input_misses == 0
    assert np.array_equal(s4.result.poses, s.result.poses)
    late = Robots({0: 0.01, 1: 0.1})  # 0.1 s > the tick: realtime at factor 4 holds robot 1's input
    s_rt = sim(late, "realtime", tick_s=0.0625)
    late.run(s_rt.run())
    assert s_rt.result.input_misses >= 3 and late.t == pytest.approx(4 * 0.0625)


def test_max_runtime_stops_a_run_whose_clock_reaches_it_and_keeps_its_steps():
    """Robot 1 needs 0.4 s per step (the run would take 1.6 s); a limit of 1.0 s stops it in step 2."""
    full = Robots({0: 0.01, 1: 0.4})
    s = sim(full, "realtime-wait")
    full.run(s.run())
    limited = Robots({0: 0.01, 1: 0.4})
    s2 = sim(limited, "realtime-wait", max_runtime_s=1.0)
    with pytest.raises(RuntimeLimit, match=r"max_runtime_s=1 s at step 2 of 4 \(1 of 2 inputs of it in\)"):
        limited.run(s2.run())
    r = s2.result
    assert r.steps_done == 2 and r.end_time == pytest.approx(1.0) and limited.t == pytest.approx(1.0)
    assert np.array_equal(r.poses[:3], s.result.poses[:3])  # what it did before the limit is kept


def test_after_the_last_step_the_agent_resends_its_input_until_stop(paper_exact):
    """The last input may be lost and the simulator waits for it: re-send until STOP comes."""
    src = Script({"pose": [(0.0, pose(0, 0)), (0.0, pose(1, 0))],
                  "control": [(0.35, Command(source="sim", run="", kind=int(CommandKind.STOP), k=1, reason="done"))]})
    no_wait = paper_exact.model_copy(update={"policy": PolicySettings(name="no-wait")})
    lp = loop(no_wait, src, steps=1, resend_s=0.02, linger_s=5.0)  # no peer answers: iterations end on deadline
    src.run(lp.run())
    inputs = src.sent_on("input")
    # the step ends at 0.25 s (three no-wait deadlines of δt/3), STOP comes 0.1 s later
    assert lp.stopped == "done" and src.t == pytest.approx(0.35)
    assert len(inputs) >= 4 and all(m is inputs[0][1] for _, m in inputs)
    bounded = Script({"pose": [(0.0, pose(0, 0)), (0.0, pose(1, 0))]})
    lp2 = loop(no_wait, bounded, steps=1, resend_s=0.02, linger_s=0.5)
    bounded.run(lp2.run())
    assert lp2.stopped is None and bounded.t == pytest.approx(0.25 + 0.5, abs=0.03)  # the linger is bounded
