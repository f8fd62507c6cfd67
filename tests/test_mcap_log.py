"""MCAP logs of a run (cmffc[mcap]), read back by readers written by others."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mcap_ros2", reason="MCAP logs need cmffc[mcap]")
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

CLI = [sys.executable, "-m", "cmffc.cli"]


@pytest.fixture(scope="module")
def sphere_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap")
    done = subprocess.run(
        [*CLI, "simulate", "polish-sphere-ur5", "--out", str(out / "run"), "--mcap",
         str(out / "run.mcap")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    csv = np.genfromtxt(out / "run" / "polish-sphere-ur5.csv", delimiter=",", names=True)
    return out / "run.mcap", csv


def messages(path):
    """(topic, schema name, raw bytes, decoded) of every message, in log order."""
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, schema.name, message.data, decoded, message.log_time)
            for schema, channel, message, decoded in reader.iter_decoded_messages()
        ]


def test_every_message_deserialises_with_ros_2_jazzy_s_own_definitions(sphere_log):
    from rosbags.typesys import Stores, get_typestore

    path, csv = sphere_log
    store = get_typestore(Stores.ROS2_JAZZY)  # rosbags' own copy of the ROS 2 messages
    found = messages(path)
    topics = {t for t, *_ in found}
    assert {"/joint_states", "/cmffc/contact_wrench", "/cmffc/tool_pose", "/cmffc/status"} <= topics
    for topic, schema, raw, decoded, _ in found:
        message = store.deserialize_cdr(raw, schema)
        if topic == "/joint_states":
            assert list(message.name) == list(decoded.name)
            np.testing.assert_array_equal(message.position, decoded.position)
        elif topic == "/cmffc/contact_wrench":
            assert message.wrench.force.z == decoded.wrench.force.z
        elif topic == "/cmffc/status":
            assert message.message == decoded.message
    # one message of each kind per logged sample
    for topic in ("/joint_states", "/cmffc/contact_wrench", "/cmffc/tool_pose"):
        assert sum(1 for t, *_ in found if t == topic) == len(csv)


def test_the_contact_wrench_along_the_normal_is_the_csv_s_contact_force(sphere_log):
    from cmffc.scenario import build
    from cmffc.scenario.cases import scenario

    path, csv = sphere_log
    sphere = build(scenario("polish-sphere-ur5")).plane
    wrenches = [d for t, _, _, d, _ in messages(path) if t == "/cmffc/contact_wrench"]
    times = [d for t, _, _, _, d in messages(path) if t == "/cmffc/contact_wrench"]
    np.testing.assert_allclose(np.array(times) * 1e-9, csv["t"], rtol=0, atol=1e-9)
    for k in range(0, len(csv), 7):
        w = wrenches[k].wrench.force
        position = np.array([csv["actual_x"][k], csv["actual_y"][k], csv["actual_z"][k]])
        normal = sphere.surface_normal(position)
        along = w.x * normal[0] + w.y * normal[1] + w.z * normal[2]
        assert along == pytest.approx(csv["contact_force"][k], rel=1e-9, abs=1e-12)
    assert max(csv["contact_force"]) > 5.0  # the job pressed


def test_the_joint_states_carry_the_model_s_joints(sphere_log):
    from cmffc.scenario import build
    from cmffc.scenario.cases import scenario

    path, _ = sphere_log
    robot = build(scenario("polish-sphere-ur5")).robot
    names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
    states = [d for t, _, _, d, _ in messages(path) if t == "/joint_states"]
    assert list(states[0].name) == names
    assert all(len(s.position) == len(names) for s in states)
    assert states[0].header.frame_id == "base"


def test_the_schemas_are_ros_2_jazzy_s_field_for_field():
    from rosbags.typesys import Stores, get_typestore

    from cmffc.analysis.mcap_log import DEFINITIONS

    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in DEFINITIONS.items():
        own = [
            line.split()[:2]
            for line in text.split("=" * 80)[0].splitlines()
            if line.strip() and "=" not in line.split()[1]
        ]
        fields = store.fielddefs[name][1]
        assert [f[0] for f in fields] == [n for _, n in own], name
