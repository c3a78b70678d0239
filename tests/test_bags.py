"""``neurotrack export``: a run as a ROS 2 bag.  Each bag is read back with rosbags' own
reader and typestore, and every message is checked against the run's columns: the number
per topic, the stamps (the run's time to the nearest nanosecond), the poses, yaws,
twists, covariances, readings only at the steps they arrived (headers at the time they
were taken), commands and torques per step, the Path equal to the reference.  Bad input
is refused with one line, exit 2, and nothing written."""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from neurotrack import COLUMNS, load_scenario, simulate, write_run
from neurotrack.cli import app
from neurotrack.errors import InputError
from neurotrack.io import bags

runner = CliRunner()
STORE = get_typestore(Stores.ROS2_JAZZY)
C = {name: i for i, name in enumerate(COLUMNS)}

# Readings every 2nd step for the twist and every 10th for the pose, some pose readings
# lost, both late: arrival steps and header stamps that differ from the log's.
OVERRIDES = {
    "sim.duration": 2.0,
    "sensors.twist_rate": 50.0,
    "sensors.twist_latency": 1,
    "sensors.pose_latency": 3,
    "sensors.pose_dropout": 0.3,
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(run directory, Result) of a short dynamic run with a UKF."""
    result = simulate(load_scenario("report", overrides=OVERRIDES))
    return write_run(result, tmp_path_factory.mktemp("runs") / "run"), result


@pytest.fixture(scope="module")
def exported(run, tmp_path_factory):
    """The run exported by the CLI: {"mcap": file, "rosbag2": directory}."""
    run_dir, _ = run
    where = tmp_path_factory.mktemp("bags")
    paths = {"mcap": where / "run.mcap", "rosbag2": where / "run_bag"}
    for fmt, path in paths.items():
        outcome = runner.invoke(app, ["export", str(run_dir), "--out", str(path), "--format", fmt])
        assert outcome.exit_code == 0, outcome.output
    return paths


def read_bag(path: Path):
    """({topic: msgtype}, {topic: [(log time ns, message)]}) with rosbags' reader."""
    messages = defaultdict(list)
    with Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, when, raw in reader.messages():
            messages[conn.topic].append((when, STORE.deserialize_cdr(raw, conn.msgtype)))
    return types, messages


def ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def yaw(q) -> float:
    """The rotation about z of a unit quaternion with no x, y part."""
    assert q.x == 0.0 and q.y == 0.0
    assert math.isclose(q.z**2 + q.w**2, 1.0, abs_tol=1e-15)
    return 2.0 * math.atan2(q.z, q.w)


def same_angle(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) < 1e-12


def check_pose(pose, x, y, theta):
    assert (pose.position.x, pose.position.y, pose.position.z) == (x, y, 0.0)
    assert same_angle(yaw(pose.orientation), theta)


def check_twist(twist, v, omega):
    assert (twist.linear.x, twist.linear.y, twist.linear.z) == (v, 0.0, 0.0)
    assert (twist.angular.x, twist.angular.y, twist.angular.z) == (0.0, 0.0, omega)


def expected_cov(entries: dict[int, float]) -> np.ndarray:
    """A 6×6 (x, y, z, roll, pitch, yaw) covariance, row-major, with the given (row, col)
    = (i, i) diagonal entries."""
    cov = np.zeros((6, 6))
    for i, value in entries.items():
        cov[i, i] = value
    return cov.ravel()


@pytest.mark.parametrize("fmt", ["mcap", "rosbag2"])
def test_every_message_equals_the_run(run, exported, fmt):
    _, result = run
    d, sensors = result.data, result.scenario.sensors
    n = d.shape[0]
    steps = np.rint(d[:, C["t"]] * 1e9).astype(np.int64)
    # The oracle of the stamps: k·dt in ns, to the nanosecond.
    assert np.all(np.abs(steps - np.arange(n) * result.scenario.sim.dt * 1e9) <= 1)
    types, got = read_bag(exported[fmt])

    assert types == {t.name: t.msgtype for t in bags.TOPICS}
    twist_steps = np.flatnonzero(np.isfinite(d[:, C["z_v"]]))
    pose_steps = np.flatnonzero(np.isfinite(d[:, C["z_x"]]))
    assert 0 < len(pose_steps) < n // 10 + 1  # some pose readings lost: a real test
    assert {topic: len(items) for topic, items in got.items()} == {
        "/ground_truth/odom": n,
        "/odometry/filtered": n,
        "/sensors/twist": len(twist_steps),
        "/sensors/pose": len(pose_steps),
        "/cmd_vel": n,
        "/joint_states": n,
        "/reference/path": 1,
        "/reference/pose": n,
        "/tf": n,
    }

    for k, (when, m) in enumerate(got["/ground_truth/odom"]):
        row = d[k]
        assert when == ns(m) == steps[k]
        assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link")
        check_pose(m.pose.pose, row[C["x"]], row[C["y"]], row[C["theta"]])
        check_twist(m.twist.twist, row[C["v"]], row[C["omega"]])
        assert not m.pose.covariance.any() and not m.twist.covariance.any()

    for k, (when, m) in enumerate(got["/odometry/filtered"]):
        row = d[k]
        assert when == ns(m) == steps[k]
        assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_link_estimate")
        check_pose(m.pose.pose, row[C["x_hat"]], row[C["y_hat"]], row[C["theta_hat"]])
        check_twist(m.twist.twist, row[C["v_hat"]], row[C["omega_hat"]])
        pose_cov = {0: row[C["P_xx"]], 1: row[C["P_yy"]], 5: row[C["P_thth"]]}
        assert np.array_equal(m.pose.covariance, expected_cov(pose_cov))
        twist_cov = {0: row[C["P_vv"]], 5: row[C["P_ww"]]}
        assert np.array_equal(m.twist.covariance, expected_cov(twist_cov))

    dt_ns = round(result.scenario.sim.dt * 1e9)
    for (when, m), k in zip(got["/sensors/twist"], twist_steps, strict=True):
        row = d[k]
        assert when == steps[k]
        assert ns(m) == steps[k] - sensors.twist_latency * dt_ns  # taken 1 step earlier
        assert m.header.frame_id == "base_link"
        check_twist(m.twist.twist, row[C["z_v"]], row[C["z_omega"]])
        cov = {0: sensors.v_std**2, 5: sensors.omega_std**2}
        assert np.array_equal(m.twist.covariance, expected_cov(cov))

    for (when, m), k in zip(got["/sensors/pose"], pose_steps, strict=True):
        row = d[k]
        assert when == steps[k]
        assert ns(m) == steps[k] - sensors.pose_latency * dt_ns
        assert m.header.frame_id == "odom"
        check_pose(m.pose.pose, row[C["z_x"]], row[C["z_y"]], row[C["z_theta"]])
        cov = {0: sensors.pose_std**2, 1: sensors.pose_std**2, 5: sensors.heading_std**2}
        assert np.array_equal(m.pose.covariance, expected_cov(cov))

    for k, (when, m) in enumerate(got["/cmd_vel"]):
        assert when == steps[k]
        check_twist(m, d[k, C["v_cmd"]], d[k, C["omega_cmd"]])

    for k, (when, m) in enumerate(got["/joint_states"]):
        assert when == ns(m) == steps[k]
        assert m.name == ["wheel_right", "wheel_left"]
        assert m.position.size == 0 and m.velocity.size == 0
        assert m.effort.tolist() == [d[k, C["tau_r"]], d[k, C["tau_l"]]]

    [(when, path)] = got["/reference/path"]
    assert when == ns(path) == steps[0] and path.header.frame_id == "odom"
    assert len(path.poses) == n
    for k, (p, (when, m)) in enumerate(zip(path.poses, got["/reference/pose"], strict=True)):
        row = d[k]
        assert when == ns(m) == ns(p) == steps[k]
        assert m.header.frame_id == p.header.frame_id == "odom"
        check_pose(m.pose, row[C["x_ref"]], row[C["y_ref"]], row[C["theta_ref"]])
        check_pose(p.pose, row[C["x_ref"]], row[C["y_ref"]], row[C["theta_ref"]])

    for k, (when, m) in enumerate(got["/tf"]):
        row = d[k]
        assert when == steps[k]
        truth, estimate = m.transforms
        for tf, child, (x, y, th) in (
            (truth, "base_link", ("x", "y", "theta")),
            (estimate, "base_link_estimate", ("x_hat", "y_hat", "theta_hat")),
        ):
            assert ns(tf) == steps[k]
            assert (tf.header.frame_id, tf.child_frame_id) == ("odom", child)
            tr = tf.transform.translation
            assert (tr.x, tr.y, tr.z) == (row[C[x]], row[C[y]], 0.0)
            assert same_angle(yaw(tf.transform.rotation), row[C[th]])


def test_the_rosbag2_layout_is_a_directory_with_metadata(exported):
    folder = exported["rosbag2"]
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "run_bag.mcap"]
    text = (folder / "metadata.yaml").read_text(encoding="utf-8")
    assert "storage_identifier: mcap" in text and "version: 9" in text
    assert exported["mcap"].read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_the_reference_path_is_latched(exported):
    with Reader(exported["mcap"]) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert [q.durability.name for q in qos["/reference/path"]] == ["TRANSIENT_LOCAL"]
    assert qos["/tf"] == []


def test_a_start_time_shifts_every_stamp(run, exported, tmp_path):
    run_dir, _ = run
    start = 1_700_000_000_123_456_789
    out = tmp_path / "late.mcap"
    outcome = runner.invoke(
        app, ["export", str(run_dir), "--out", str(out), "--start-ns", f"{start}"]
    )
    assert outcome.exit_code == 0, outcome.output
    _, base = read_bag(exported["mcap"])
    _, late = read_bag(out)
    assert base.keys() == late.keys()
    for topic in base:
        for (w0, m0), (w1, m1) in zip(base[topic], late[topic], strict=True):
            assert w1 == w0 + start
            if hasattr(m0, "header"):
                assert ns(m1) == ns(m0) + start


def test_a_kinematic_run_has_no_joint_states_and_oracle_covariances_are_zero(tmp_path):
    scenario = load_scenario(
        "report",
        overrides={"sim.duration": 0.5, "sim.mode": "kinematic", "estimator.kind": "oracle"},
    )
    result = simulate(scenario)
    counts = bags.write_bag(result, tmp_path / "k.mcap")
    types, got = read_bag(tmp_path / "k.mcap")
    assert "/joint_states" not in types and "/joint_states" not in counts
    assert {t: len(v) for t, v in got.items()} == counts
    for _, m in got["/odometry/filtered"]:
        assert not m.pose.covariance.any()


@given(
    t=st.lists(st.floats(0, 1e6, allow_nan=False), min_size=1, max_size=20),
    start=st.integers(0, 2**62),
)
def test_stamps_are_the_time_to_the_nearest_nanosecond(t, start):
    got = bags.stamps(np.array(t), start)
    for value, stamp in zip(t, got, strict=True):
        exact = Fraction(value) * 10**9  # the float's own value, in exact arithmetic
        # Half a nanosecond of rounding, plus the rounding of the float product t·1e9.
        slack = Fraction(1, 2) + Fraction(value * 1e9) / 2**52
        assert abs(Fraction(int(stamp) - start) - exact) <= slack


# ------------------------------------------------------------------------- bad input


def _refused(args, *paths_absent: Path) -> str:
    outcome = runner.invoke(app, ["export", *map(str, args)])
    assert outcome.exit_code == 2, outcome.output
    message = outcome.output.strip()
    assert message.startswith("error: ") and "\n" not in message
    assert "Traceback" not in message
    for path in paths_absent:
        assert not path.exists()
    return message


def test_not_a_run_directory_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    message = _refused([tmp_path / "empty", "--out", tmp_path / "x.mcap"], tmp_path / "x.mcap")
    assert "not a run directory" in message


def test_an_existing_out_is_kept_without_force(run, tmp_path):
    run_dir, _ = run
    for fmt in ("mcap", "rosbag2"):
        out = tmp_path / f"taken-{fmt}.mcap"
        out.write_text("mine", encoding="utf-8")
        message = _refused([run_dir, "--out", out, "--format", fmt])
        assert "exists" in message and "--force" in message
        assert out.read_text(encoding="utf-8") == "mine"
    out = tmp_path / "taken-mcap.mcap"
    outcome = runner.invoke(app, ["export", str(run_dir), "--out", str(out), "--force"])
    assert outcome.exit_code == 0, outcome.output
    types, _ = read_bag(out)
    assert set(types) == {t.name for t in bags.TOPICS}
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine", encoding="utf-8")
    _refused([run_dir, "--out", folder, "--format", "rosbag2"])
    assert (folder / "notes.txt").is_file()
    args = ["export", str(run_dir), "--out", str(folder), "--format", "rosbag2", "--force"]
    outcome = runner.invoke(app, args)
    assert outcome.exit_code == 0, outcome.output
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "mine.mcap"]
    assert set(read_bag(folder)[0]) == {t.name for t in bags.TOPICS}


@pytest.mark.parametrize(
    ("make", "name", "fmt", "words"),
    [
        (None, "run.bag", "mcap", "must end in .mcap"),
        ("dir", "d.mcap", "mcap", "is a directory"),
    ],
)
def test_an_mcap_out_that_cannot_be_one_is_refused(run, tmp_path, make, name, fmt, words):
    run_dir, _ = run
    out = tmp_path / name
    if make == "dir":
        out.mkdir()
    message = _refused([run_dir, "--out", out, "--format", fmt, "--force"])
    assert words in message
    assert out.is_dir() == (make == "dir")


def test_the_run_directory_is_never_replaced(run, tmp_path):
    run_dir, _ = run
    for out in (run_dir, run_dir.parent):
        message = _refused([run_dir, "--out", out, "--format", "rosbag2", "--force"])
        assert "is the run directory" in message
    assert (run_dir / "timeseries.csv").is_file()


def test_missing_rosbags_names_the_install_command(run, tmp_path, monkeypatch):
    run_dir, _ = run
    for name in ("rosbags", "rosbags.rosbag2", "rosbags.typesys"):
        monkeypatch.setitem(sys.modules, name, None)  # import now raises ImportError
    out = tmp_path / "x.mcap"
    message = _refused([run_dir, "--out", out], out)
    assert "rosbags" in message and "pip install 'neurotrack[ros]'" in message


def test_a_failure_while_writing_leaves_nothing(run, tmp_path, monkeypatch):
    _, result = run

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(bags._Messages, "tf", broken)
    for fmt, name in (("mcap", "x.mcap"), ("rosbag2", "x")):
        with pytest.raises(RuntimeError, match="disk on fire"):
            bags.write_bag(result, tmp_path / name, fmt)
        assert list(tmp_path.iterdir()) == []  # no bag, no temporary
    old = tmp_path / "old.mcap"
    old.write_text("old", encoding="utf-8")
    with pytest.raises(RuntimeError):
        bags.write_bag(result, old, force=True)
    assert old.read_text(encoding="utf-8") == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["old.mcap"]


def test_the_documentation_lists_every_topic():
    text = (Path(__file__).resolve().parents[1] / "docs" / "ros2_bags.md").read_text("utf-8")
    rows = {line.split("|")[1].strip(" `"): line.split("|")[2].strip(" `")
            for line in text.splitlines() if line.startswith("| `/")}  # fmt: skip
    assert rows == {t.name: t.msgtype for t in bags.TOPICS}


# ------------------------------------------------------- reading a bag back (item 3's side)


def test_read_series_gives_the_runs_readings_and_states(run, exported):
    _, result = run
    d = result.data
    steps = np.rint(d[:, C["t"]] * 1e9).astype(np.int64)
    lag = round(result.scenario.sensors.pose_latency * result.scenario.sim.dt * 1e9)
    for bag in exported.values():
        got = bags.read_series(
            bag,
            {"/sensors/pose": "pose", "/sensors/twist": "twist", "/odometry/filtered": "twist",
             "/ground_truth/odom": "pose"},
        )  # fmt: skip
        pose = got["/sensors/pose"]
        arrived = np.flatnonzero(np.isfinite(d[:, C["z_x"]]))
        assert pose.msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert np.array_equal(pose.log_ns, steps[arrived])
        assert np.array_equal(pose.stamp_ns, steps[arrived] - lag)
        assert np.array_equal(pose.values[:, :2], d[arrived][:, [C["z_x"], C["z_y"]]])
        wrapped = np.remainder(pose.values[:, 2] - d[arrived, C["z_theta"]] + np.pi, 2 * np.pi)
        assert np.allclose(wrapped, np.pi, rtol=0, atol=1e-12)
        sensors = result.scenario.sensors
        assert np.all(
            pose.variances == [sensors.pose_std**2, sensors.pose_std**2, sensors.heading_std**2]
        )
        twist = got["/sensors/twist"]
        arrived = np.flatnonzero(np.isfinite(d[:, C["z_v"]]))
        assert np.array_equal(twist.values, d[arrived][:, [C["z_v"], C["z_omega"]]])
        estimate = got["/odometry/filtered"]
        assert np.array_equal(estimate.stamp_ns, steps)
        assert np.array_equal(estimate.values, d[:, [C["v_hat"], C["omega_hat"]]])
        assert np.array_equal(estimate.variances, d[:, [C["P_vv"], C["P_ww"]]])
        truth = got["/ground_truth/odom"]
        assert np.array_equal(truth.values[:, :2], d[:, [C["x"], C["y"]]])


def test_a_stamped_type_without_covariance_reads_nan_variances(tmp_path):
    t = STORE.types
    path = tmp_path / "b"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/p", "geometry_msgs/msg/PoseStamped", typestore=STORE)
        # A quarter turn about z seen as a general quaternion: yaw π/2.
        q = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sqrt(0.5), w=math.sqrt(0.5))
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0), orientation=q
        )
        header = t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=5), frame_id="odom"
        )
        message = t["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)
        writer.write(conn, 7, STORE.serialize_cdr(message, conn.msgtype))
        # Yaw ψ = 0.7 then a roll φ = 0.3 (q = q_z(ψ) q_x(φ)): the yaw read is still ψ.
        cz, sz, cx, sx = math.cos(0.35), math.sin(0.35), math.cos(0.15), math.sin(0.15)
        pose.orientation = t["geometry_msgs/msg/Quaternion"](
            x=cz * sx, y=sz * sx, z=sz * cx, w=cz * cx
        )
        writer.write(conn, 8, STORE.serialize_cdr(message, conn.msgtype))
    got = bags.read_series(path, {"/p": "pose"})["/p"]
    assert got.stamp_ns.tolist() == [3_000_000_005] * 2 and got.log_ns.tolist() == [7, 8]
    expected = [[1.0, 2.0, math.pi / 2], [1.0, 2.0, 0.7]]
    assert np.allclose(got.values, expected, rtol=0, atol=1e-15)
    assert np.isnan(got.variances).all()


def _empty_bag(path: Path, with_topic: bool) -> Path:
    """A bag without messages, or (``with_topic``) with /sensors/pose empty and one message
    on another topic."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        if with_topic:
            writer.add_connection("/sensors/pose", "nav_msgs/msg/Odometry", typestore=STORE)
            other = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
            text = STORE.types["std_msgs/msg/String"](data="hello")
            writer.write(other, 1, STORE.serialize_cdr(text, other.msgtype))
    return path


@pytest.mark.parametrize(
    ("case", "topics", "words"),
    [
        ("missing topic", {"/odom": "twist"}, "no topic /odom; the bag has /cmd_vel, "),
        ("wrong type", {"/cmd_vel": "twist"}, "is geometry_msgs/msg/Twist; a twist topic must"),
        ("wrong type", {"/reference/path": "pose"}, "is nav_msgs/msg/Path; a pose topic must"),
        ("unknown role", {"/tf": "tf"}, "unknown role 'tf'"),
        ("empty bag", {"/sensors/pose": "pose"}, "the bag holds no messages"),
        ("empty topic", {"/sensors/pose": "pose"}, "topic /sensors/pose holds no messages"),
        ("truncated", {"/sensors/pose": "pose"}, "not a readable ROS 2 bag"),
        ("zero bytes", {"/sensors/pose": "pose"}, "not a readable ROS 2 bag"),
        ("not a bag", {"/sensors/pose": "pose"}, "not a readable ROS 2 bag"),
        ("absent", {"/sensors/pose": "pose"}, "no such bag"),
        ("damaged message", {"/p": "pose"}, "topic /p: message 1 cannot be decoded as"),
    ],
)
def test_a_bad_bag_is_one_input_error(exported, tmp_path, case, topics, words):
    bag = exported["mcap"]
    if case == "empty bag":
        bag = _empty_bag(tmp_path / "empty", with_topic=False)
    elif case == "empty topic":
        bag = _empty_bag(tmp_path / "empty", with_topic=True)
    elif case in ("truncated", "zero bytes"):
        raw = bag.read_bytes()
        bag = tmp_path / "cut.mcap"
        bag.write_bytes(raw[: len(raw) // 2] if case == "truncated" else b"")
    elif case == "not a bag":
        bag = tmp_path / "notes.mcap"
        bag.write_text("not a bag", encoding="utf-8")
    elif case == "absent":
        bag = tmp_path / "nowhere.mcap"
    elif case == "damaged message":
        bag = tmp_path / "damaged"
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection("/p", "geometry_msgs/msg/PoseStamped", typestore=STORE)
            writer.write(conn, 1, b"\x00\x01\x00\x00\xff")  # a CDR header, then 1 byte
    with pytest.raises(InputError) as info:
        bags.read_series(bag, topics)
    message = str(info.value)
    assert words in message and "\n" not in message
