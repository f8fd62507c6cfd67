"""The runtime-target stream of ``cmffc rsi``: messages, sources, and their refusals."""

from __future__ import annotations

import io
import json
import socket
import time

import numpy as np
import pytest

from cmffc import ConfigError
from cmffc.drivers.targets import LineTargets, UdpTargets, parse_target
from cmffc.scenario import build
from cmffc.scenario import cases as paper


def test_a_target_message_gives_a_pose_or_a_position_and_a_force():
    t = parse_target('{"t": 2.5, "position": [0.5, 0.1, 0.4], "force": 15}')
    assert t.t == 2.5
    assert t.force == 15.0
    assert t.pose is None
    np.testing.assert_allclose(t.position, [0.5, 0.1, 0.4])
    t = parse_target(json.dumps({"position": [1, 2, 3], "rotation": np.eye(3).tolist()}))
    assert t.position is None
    assert t.pose is not None
    np.testing.assert_allclose(t.pose[:3, 3], [1, 2, 3])
    t = parse_target(json.dumps({"pose": np.eye(4).tolist(), "wrench": [0, 0, 9, 0, 0, 0]}))
    assert t.t is None
    assert t.wrench[2] == 9.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("not json", "not JSON"),
        ("[1, 2]", "JSON object"),
        ('{"position": [1, 2]}', r"position = \[1, 2\]: give 3 finite"),
        ('{"position": [1, 2, "x"]}', "give 3 finite"),
        ('{"pose": [[1, 0], [0, 1]]}', "pose .* give 4x4"),
        ('{"speed": 1}', "'speed' is not known; use t, pose, position"),
        ('{"t": 1}', "sets nothing"),
        ('{"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}', "rotation needs a position"),
        ('{"force": 1, "wrench": [0, 0, 1, 0, 0, 0]}', "force or wrench"),
        ('{"force": NaN}', "force = nan"),
    ],
)
def test_a_bad_target_message_is_refused_with_its_key(text, match):
    with pytest.raises(ConfigError, match=match):
        parse_target(text)


def test_timed_targets_wait_for_their_time_and_hold_those_behind_them():
    lines = (
        "\n".join(
            [
                '{"force": 12}',
                '{"t": 1.0, "force": 13}',
                '{"force": 14}',
                "oops",
                '{"t": 2, "force": 15}',
            ]
        )
        + "\n"
    )
    source = LineTargets(io.StringIO(lines))
    source._reader.join(timeout=30)  # a StringIO is read at once
    assert [x.force for x in source.due(0.5)] == [12.0]
    assert [x.force for x in source.due(1.0)] == [13.0, 14.0]  # in the order sent
    assert source.due(1.5) == []
    assert [x.force for x in source.due(2.0)] == [15.0]
    assert source.rejected == 1
    assert "not JSON" in source.last_error


def test_udp_targets_arrive_without_blocking_the_cycle():
    source = UdpTargets(("127.0.0.1", 0))
    try:
        assert source.due(0.0) == []  # nothing sent: returns at once
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b'{"force": 11}\n{"force": 12}\n', source.address)
        got: list = []
        give_up = time.monotonic() + 30.0
        while len(got) < 2 and time.monotonic() < give_up:  # loopback delivery, not timing
            got += source.due(0.0)
            time.sleep(0.001)
        assert [x.force for x in got] == [11.0, 12.0]
    finally:
        source.close()
    with pytest.raises(ConfigError, match="cannot bind"):
        UdpTargets(("192.0.2.1", 9))  # not this machine's address


def test_the_controller_refuses_a_target_off_the_object_or_with_both_kinds():
    built = build(paper.scenario("polish-plane-ur5"))
    with pytest.raises(ConfigError, match="a pose or a position, not both"):
        built.controller.set_target(pose=np.eye(4), position=np.zeros(3))
    with pytest.raises(ConfigError, match="a wrench or a force, not both"):
        built.controller.set_target(wrench=np.zeros(6), force=5.0)
    with pytest.raises(ConfigError, match="must exceed the contact threshold"):
        built.controller.set_target(force=0.1)


def test_the_guard_refuses_a_target_force_beyond_its_limit():
    built = build(paper.scenario("polish-plane-ur5"))
    guard = built.target_sink
    limit = guard.limits.force_limit
    with pytest.raises(ConfigError, match=rf"force_limit = {limit:g} N"):
        guard.set_target(force=1e9)
    with pytest.raises(ConfigError, match="force_limit"):
        guard.set_target(wrench=np.array([0.0, 0.0, 2 * limit, 0.0, 0.0, 0.0]))
    with pytest.raises(ConfigError, match="finite"):
        guard.set_target(force=float("nan"))
    guard.set_target(force=0.5 * limit)  # within the limit: taken


def test_a_session_counts_a_target_beyond_the_limit_as_rejected():
    from cmffc.drivers.cycle import CorrectionLimits, CycleSettings, RobotCycle

    built = build(paper.scenario("polish-plane-ur5"))

    class Stream:
        rejected, last_error = 0, ""

        def __init__(self) -> None:
            self.sent = False

        def due(self, t):
            if self.sent:
                return []
            self.sent = True
            return [parse_target('{"force": 1e9}')]

    limits = CorrectionLimits(3.0, 0.7, 250.0, 45.0)
    cycle = RobotCycle(built.controller, built.robot, built.q0,
                       CycleSettings(0.004, "absolute", limits), "cartesian",
                       targets=Stream(), target_sink=built.target_sink)  # fmt: skip
    cycle.start(built.q0)
    cycle.step(0.0, built.q0, None, np.zeros(6))
    assert cycle.report.targets_rejected == 1
    assert cycle.report.targets_applied == 0
    assert "force_limit" in cycle.report.target_error


def test_udp_targets_read_only_their_first_sender():
    source = UdpTargets(("127.0.0.1", 0))
    try:
        with (
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as planner,
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other,
        ):
            planner.sendto(b'{"force": 11}\n', source.address)
            got: list = []
            give_up = time.monotonic() + 30.0
            while not got and time.monotonic() < give_up:  # loopback delivery, not timing
                got += source.due(0.0)
                time.sleep(0.001)
            other.sendto(b'{"force": 99}\n', source.address)
            planner.sendto(b'{"force": 12}\n', source.address)
            while (len(got) < 2 or source.others < 1) and time.monotonic() < give_up:
                got += source.due(0.0)
                time.sleep(0.001)
        assert [x.force for x in got] == [11.0, 12.0]  # never the other sender's 99
        assert source.others == 1
    finally:
        source.close()
