"""The e-stop path through Zenoh rings, with real sessions: serve's tick and the robot's.

A real Zenoh session (listening on 127.0.0.1, multicast scouting off) plays serve's side (a
RobotService ticked by hand) or the robot's (RobotIntake with the ring `taskctl robot`
attaches); a plain client puts the e-stop as docs/protocol.md says. No Python callback carries
the e-stop: if the ring were not read at the tick, nothing would engage.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from _taskctl_net import ROBOTS, PlainClient, Watch, free_endpoint, wait_until

from taskctl.control.controller import Controller
from taskctl.link.inboxes import ESTOP_RING_CAPACITY
from taskctl.link.messages import JointState, encode_joint_state
from taskctl.link.session import Link, LinkSettings, estop_key
from taskctl.model.robot_model import load_robot
from taskctl.robot.guard import Guard, GuardSettings
from taskctl.robot.intake import RobotIntake
from taskctl.robot.latch_file import LatchFile
from taskctl.robot.process import guard_limits
from taskctl.serve.config import ServeConfig
from taskctl.serve.service import RobotService

ROBOT_FILE = ROBOTS / "zrobot.dh"
ESTOP = estop_key("zrobot")


@pytest.fixture
def serve_side() -> Iterator[tuple[RobotService, PlainClient, Watch]]:
    """A RobotService on a listening session, a client connected to it, its command watch."""
    endpoint = free_endpoint()
    robot, rf = load_robot(ROBOT_FILE)
    controller = Controller.from_robot_file(rf, robot, dt=1 / 500)
    with Link.open(LinkSettings(listen=(endpoint,)), "listen") as link:
        service = RobotService(link, robot, controller, ServeConfig(robots=(ROBOT_FILE,)), [])
        client = PlainClient(endpoint)
        try:
            yield service, client, client.watch(service.keys.command)
        finally:
            client.close()
            service.goal_queue.close()
            controller.close()


def _tick_until(service: RobotService, state: str, timeout_s: float) -> bool:
    """Tick the service (as serve's loop does) until its report is in `state`, or time out."""

    def ticked() -> bool:
        service.tick(time.perf_counter())
        return service.report.state == state

    return wait_until(ticked, timeout_s, poll_s=0.002)


def test_an_estop_put_latches_serve_at_a_tick_and_a_release_frees_it(
    serve_side: tuple[RobotService, PlainClient, Watch],
) -> None:
    """Engage → state estop, q̇ = 0 commanded at the measured q; release → no goal, latch clear."""
    service, client, command = serve_side
    q = [0.1, -0.2, 0.3]
    client.put(service.keys.state, encode_joint_state(JointState(q=np.array(q), stamp=1.0)))
    assert wait_until(lambda: service.states.latest()[0] is not None, 10)
    client.put(ESTOP, {"engage": True, "source": "pendant", "reason": "door open"})
    assert _tick_until(service, "estop", 10), service.report
    reason = service.report.hold_reason
    assert reason is not None and "pendant" in reason and "door open" in reason
    assert wait_until(lambda: command.get("qdot") == [0.0, 0.0, 0.0], 10), command.snapshot()
    assert command.get("q") == q
    client.put(ESTOP, {"release": True})
    assert _tick_until(service, "holding", 10), service.report  # the state is old: holding
    assert service.estop.latest()[0] is False and service.goals.latest() is None


def test_the_robots_latch_reaches_serve_through_the_health_ring(
    serve_side: tuple[RobotService, PlainClient, Watch],
) -> None:
    """A health report with estop true (the robot's persisted latch) holds serve in estop."""
    service, client, _ = serve_side
    client.put(service.keys.state, encode_joint_state(JointState(q=np.zeros(3), stamp=1.0)))
    health = {"schema": 1, "robot": "zrobot", "seq": 1, "stamp": 1.0, "driver": "kinematic"}
    health |= {"interface": "velocity", "estop": True, "estop_reason": "from disk"}
    client.put(service.keys.health, health)
    assert _tick_until(service, "estop", 10), service.report
    assert "latched on the robot (from disk)" in (service.report.hold_reason or "")


def test_an_estop_put_stops_the_robot_in_the_tick_that_reads_it_then_persists(
    tmp_path: Path,
) -> None:
    """The tick that reads the engage returns q̇ = 0 and estop; the file follows persist_latch."""
    robot, rf = load_robot(ROBOT_FILE)
    guard = Guard(guard_limits(robot, rf), GuardSettings(), started_wall=time.time())
    latch = LatchFile(tmp_path, robot.name)
    intake = RobotIntake(
        guard,
        latch,
        robot.nq,
        command_key="taskctl/zrobot/command",
        estop_key=ESTOP,
        resume_key="taskctl/zrobot/resume",
    )
    endpoint = free_endpoint()
    with Link.open(LinkSettings(listen=(endpoint,)), "listen") as link:
        intake.attach_estop(link.subscribe_latest(ESTOP, ESTOP_RING_CAPACITY))
        client = PlainClient(endpoint)
        try:
            q = np.zeros(robot.nq)
            client.put(ESTOP, {"engage": True, "reason": "flood test"})
            ticks: list[tuple[np.ndarray, bool]] = []

            def ticked() -> bool:  # one tick of the robot loop: does the e-stop hold?
                ticks.append(intake.tick(q, time.perf_counter(), 0.002))
                return ticks[-1][1]

            assert wait_until(ticked, 10, poll_s=0.002) and not np.any(ticks[-1][0])
            assert guard.estop_reason is not None and "flood test" in guard.estop_reason
            assert not latch.read().engaged  # in memory first: the loop persists after the tick
            intake.persist_latch()
            persisted = latch.read()
            assert persisted.engaged and "flood test" in (persisted.reason or "")
            client.put(ESTOP, {"release": True})
            assert wait_until(
                lambda: not intake.tick(q, time.perf_counter(), 0.002)[1], 10, poll_s=0.002
            )
            intake.persist_latch()
            assert not latch.read().engaged and not latch.path.exists()
        finally:
            client.close()
