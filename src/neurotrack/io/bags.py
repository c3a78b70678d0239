"""A run as a ROS 2 bag: the truth, the estimate, the readings, the commands, the torques,
the reference and the ``tf`` frames of a run directory, written with the ``rosbags`` package
(the ``ros`` extra) as one MCAP file or as a rosbag2 directory.

The topics, their message types and frames are :data:`TOPICS` (docs/ros2_bags.md has the
same table).  Frames follow REP 105: ``odom`` is the fixed world frame of the run,
``base_link`` the robot's true body frame, ``base_link_estimate`` the body frame the
estimator believes in.

Time: step k of the run, at t_k = k·dt, is stamped ``start_ns + round(t_k·1e9)``
nanoseconds of ROS time (:func:`stamps`); ``start_ns`` is 0 by default, so the bag's
clock reads the run's clock (t = 0 is 0 s, 1970-01-01 in tools that show dates).  Each
message is logged in the bag at the step it belongs to, and its header carries the same
stamp, except a reading's: its header says when the sensor took it, ``latency`` steps
before it reached the filters (``sensors.twist_latency``, ``sensors.pose_latency``).

``rosbags`` is imported inside the functions that need it, so the package works without it.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from neurotrack.atomic import atomic_directory, atomic_file
from neurotrack.errors import InputError
from neurotrack.layout import (
    C_PTT,
    C_PVV,
    C_PWW,
    C_PXX,
    C_PYY,
    C_T,
    C_TH,
    C_THH,
    C_THR,
    C_TL,
    C_TR,
    C_V,
    C_VC,
    C_VH,
    C_W,
    C_WC,
    C_WH,
    C_X,
    C_XH,
    C_XR,
    C_Y,
    C_YH,
    C_YR,
    C_ZTH,
    C_ZV,
    C_ZW,
    C_ZX,
    C_ZY,
)
from neurotrack.outputs import OutputError, check_path
from neurotrack.result import Result

INSTALL = "pip install 'neurotrack[ros]'"
"""The command that installs ``rosbags``."""

FORMATS = ("mcap", "rosbag2")
"""``mcap``: one ``.mcap`` file; ``rosbag2``: a directory with ``metadata.yaml`` and the
MCAP storage file, as ``ros2 bag record -s mcap`` writes it."""

ODOM = "odom"
BASE_LINK = "base_link"
BASE_LINK_ESTIMATE = "base_link_estimate"
WHEEL_JOINTS = ("wheel_right", "wheel_left")
"""The wheel joints of :data:`TOPICS` ``/joint_states``, named as in the MuJoCo robot."""

BAG_VERSION: Literal[9] = 9
"""rosbag2 metadata version written (ROS 2 Jazzy's)."""


@dataclass(frozen=True)
class Topic:
    """One topic of an exported bag.

    Attributes
    ----------
    name : str
    msgtype : str
        ROS 2 message type, e.g. ``nav_msgs/msg/Odometry``.
    frame : str
        ``header.frame_id`` (and ``child_frame_id`` after an arrow), or "" without a header.
    content : str
        What it holds, and when.
    """

    name: str
    msgtype: str
    frame: str
    content: str


TOPICS = (
    Topic(
        "/ground_truth/odom",
        "nav_msgs/msg/Odometry",
        f"{ODOM} → {BASE_LINK}",
        "true pose (x, y, θ) and twist (v, ω), every step; covariances zero",
    ),
    Topic(
        "/odometry/filtered",
        "nav_msgs/msg/Odometry",
        f"{ODOM} → {BASE_LINK_ESTIMATE}",
        "the estimate, every step; pose covariance diag P_xx, P_yy, P_θθ at (x, y, yaw), "
        "twist covariance P_vv, P_ωω at (x, yaw), zero where the run has none",
    ),
    Topic(
        "/sensors/twist",
        "geometry_msgs/msg/TwistWithCovarianceStamped",
        BASE_LINK,
        "the [v, ω] readings, at the steps they reached the filters; covariance "
        "sensors.v_std², omega_std² (zero with noise off)",
    ),
    Topic(
        "/sensors/pose",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        ODOM,
        "the [x, y, θ] readings, at the steps they reached the filters; covariance "
        "sensors.pose_std² (x, y), heading_std² (yaw) (zero with noise off)",
    ),
    Topic(
        "/cmd_vel",
        "geometry_msgs/msg/Twist",
        "",
        "the (v, ω) command v_cmd, omega_cmd, every step",
    ),
    Topic(
        "/joint_states",
        "sensor_msgs/msg/JointState",
        BASE_LINK,
        "effort = the applied wheel torques [tau_r, tau_l] of joints wheel_right, "
        "wheel_left, every step; absent in the kinematic mode (no torques)",
    ),
    Topic(
        "/reference/path",
        "nav_msgs/msg/Path",
        ODOM,
        "the whole reference, one pose per step, once at t = 0 (transient local)",
    ),
    Topic(
        "/reference/pose",
        "geometry_msgs/msg/PoseStamped",
        ODOM,
        "the reference pose, every step",
    ),
    Topic(
        "/tf",
        "tf2_msgs/msg/TFMessage",
        f"{ODOM} → {BASE_LINK}, {ODOM} → {BASE_LINK_ESTIMATE}",
        "the true and the estimated pose as transforms, every step",
    ),
)
"""The topics of an exported bag, in the order they are added."""


def require_rosbags() -> None:
    """Raise :class:`InputError` with the install command unless ``rosbags`` imports."""
    try:
        import rosbags.rosbag2
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise InputError(
            f"reading or writing a ROS 2 bag needs the rosbags package; install it with {INSTALL}"
        ) from None


def stamps(t: np.ndarray, start_ns: int = 0) -> np.ndarray:
    """ROS time of run times: ``start_ns + round(t·1e9)`` nanoseconds, as int64.

    Parameters
    ----------
    t : ndarray
        Run times, s.
    start_ns : int
        ROS time of t = 0, ns.
    """
    return np.int64(start_ns) + np.rint(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def check_out(
    out: str | os.PathLike, fmt: str, force: bool = False, keep: str | os.PathLike | None = None
) -> Path:
    """Check ``--out`` for a bag of format ``fmt`` before any work.

    Allowed: a new path; with ``force``, an existing one (a directory is replaced only by
    a ``rosbag2`` directory), but never ``keep`` (the run directory read) or a directory
    holding it.  An ``mcap`` file must end in ``.mcap`` (readers choose the storage by the
    suffix).

    Raises
    ------
    OutputError
        The path may not be written; the message says why and what is allowed.
    InputError
        An unknown format.
    """
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt}: unknown; formats: {', '.join(FORMATS)}")
    path = check_path(out)
    if fmt == "mcap" and path.suffix != ".mcap":
        raise OutputError(
            f"--out {path}: an MCAP bag's name must end in .mcap (or use --format rosbag2 "
            "for a bag directory)"
        )
    exists = path.exists() or path.is_symlink()
    if keep is not None and exists:
        kept, target = Path(keep).resolve(), path.resolve()
        if kept == target or target in kept.parents:
            raise OutputError(
                f"--out {path}: is the run directory {keep} or holds it, which the bag would "
                "replace; give a new path"
            )
    if exists and not force:
        raise OutputError(f"--out {path}: exists; choose a new path, or add --force to replace it")
    if exists and fmt == "mcap" and path.is_dir() and not path.is_symlink():
        raise OutputError(
            f"--out {path}: is a directory; give a new file name ending in .mcap, or "
            "--format rosbag2 to write a bag directory"
        )
    return path


def write_bag(
    result: Result,
    out: str | os.PathLike,
    fmt: str = "mcap",
    force: bool = False,
    start_ns: int = 0,
) -> dict[str, int]:
    """Write a run as a ROS 2 bag (see the module docstring and :data:`TOPICS`).

    The bag is built beside ``out`` and moved into place in one rename
    (:func:`neurotrack.atomic.atomic_file`, :func:`neurotrack.atomic.atomic_directory`):
    a failure leaves ``out`` as it was.

    Parameters
    ----------
    result : Result
        The run, e.g. from :func:`neurotrack.io.runs.load_run`.
    out : path
        ``fmt = "mcap"``: a file ending in ``.mcap``; ``"rosbag2"``: a directory, which
        gets ``metadata.yaml`` and ``<name>.mcap``.
    fmt : {"mcap", "rosbag2"}
    force : bool
        Replace what is at ``out``.
    start_ns : int
        ROS time of t = 0, ns (>= 0).

    Returns
    -------
    dict
        Topic name → number of messages written.

    Raises
    ------
    InputError
        ``rosbags`` is not installed, ``start_ns`` is negative, or ``out`` may not be
        written (:func:`check_out`).
    """
    require_rosbags()
    if start_ns < 0:
        raise InputError(f"start time {start_ns} ns: must be >= 0 (ROS time is unsigned)")
    path = check_out(out, fmt, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        if fmt == "mcap":
            with atomic_file(path, ".mcap") as (fd, tmp):
                os.close(fd)
                counts = _write(result, scratch / path.stem, start_ns)
                os.replace(scratch / path.stem / f"{path.stem}.mcap", tmp)
        else:
            with atomic_directory(path) as tmp_dir:
                counts = _write(result, scratch / path.name, start_ns)
                for item in (scratch / path.name).iterdir():
                    os.replace(item, tmp_dir / item.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return counts


def _write(result: Result, bag_dir: Path, start_ns: int) -> dict[str, int]:
    """Write the rosbag2 directory ``bag_dir`` (MCAP storage) of ``result``."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    msgs = _Messages(store.types)
    data = result.data
    scenario = result.scenario
    ns = stamps(data[:, C_T], start_ns)
    never = QosTime(0, 0)  # 0 s: the rmw default, no deadline / lifespan / lease
    latched = Qos(
        QosHistory.KEEP_LAST,
        1,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
        never,
        never,
        QosLiveliness.AUTOMATIC,
        never,
        False,
    )
    counts: dict[str, int] = {}
    with Writer(bag_dir, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for topic in TOPICS:
            if topic.name == "/joint_states" and not np.isfinite(data[:, [C_TR, C_TL]]).all():
                continue  # the kinematic mode has no torques
            qos = [latched] if topic.name == "/reference/path" else []
            connections[topic.name] = writer.add_connection(
                topic.name, topic.msgtype, typestore=store, offered_qos_profiles=qos
            )
            counts[topic.name] = 0

        def put(name: str, when: int, message: Any) -> None:
            conn = connections[name]
            writer.write(conn, when, store.serialize_cdr(message, conn.msgtype))
            counts[name] += 1

        noise = scenario.noise.enabled
        sensors = scenario.sensors
        twist_var = (sensors.v_std**2, sensors.omega_std**2) if noise else (0.0, 0.0)
        pose_var = (sensors.pose_std**2, sensors.pose_std**2, sensors.heading_std**2)
        if not noise:
            pose_var = (0.0, 0.0, 0.0)
        dt_ns = scenario.sim.dt * 1e9
        twist_lag = round(sensors.twist_latency * dt_ns)
        pose_lag = round(sensors.pose_latency * dt_ns)

        put(
            "/reference/path",
            int(ns[0]),
            msgs.path(ns, data[:, C_XR], data[:, C_YR], data[:, C_THR]),
        )
        for k, row in enumerate(data):
            when = int(ns[k])
            truth = msgs.odometry(when, BASE_LINK, row[C_X], row[C_Y], row[C_TH])
            truth.twist.twist = msgs.twist(row[C_V], row[C_W])
            put("/ground_truth/odom", when, truth)
            estimate = msgs.odometry(when, BASE_LINK_ESTIMATE, row[C_XH], row[C_YH], row[C_THH])
            estimate.twist.twist = msgs.twist(row[C_VH], row[C_WH])
            estimate.pose.covariance = _covariance6((row[C_PXX], row[C_PYY], row[C_PTT]), True)
            estimate.twist.covariance = _covariance6((row[C_PVV], row[C_PWW]), False)
            put("/odometry/filtered", when, estimate)
            if np.isfinite(row[[C_ZV, C_ZW]]).all():
                put(
                    "/sensors/twist",
                    when,
                    msgs.twist_reading(when - twist_lag, row[C_ZV], row[C_ZW], twist_var),
                )
            if np.isfinite(row[[C_ZX, C_ZY, C_ZTH]]).all():
                put(
                    "/sensors/pose",
                    when,
                    msgs.pose_reading(when - pose_lag, row[C_ZX], row[C_ZY], row[C_ZTH], pose_var),
                )
            put("/cmd_vel", when, msgs.twist(row[C_VC], row[C_WC]))
            if "/joint_states" in connections:
                put("/joint_states", when, msgs.joint_state(when, row[C_TR], row[C_TL]))
            put("/reference/pose", when, msgs.pose_stamped(when, row[C_XR], row[C_YR], row[C_THR]))
            put(
                "/tf",
                when,
                msgs.tf(
                    when,
                    ((BASE_LINK, row[C_X], row[C_Y], row[C_TH]),
                     (BASE_LINK_ESTIMATE, row[C_XH], row[C_YH], row[C_THH])),
                ),
            )  # fmt: skip
    return counts


def _covariance6(diagonal: tuple[float, ...], pose: bool) -> np.ndarray:
    """The 6×6 row-major covariance of ROS (x, y, z, roll, pitch, yaw) from a run's
    variances: pose (x, y, yaw) or twist (linear x, angular z).  Non-finite variances (a
    run without that filter) give all zeros, ROS's "covariance unknown"."""
    cov = np.zeros(36)
    if not np.isfinite(diagonal).all():
        return cov
    slots = (0, 7, 35) if pose else (0, 35)
    cov[list(slots)] = diagonal
    return cov


class _Messages:
    """Builders of the messages of :data:`TOPICS` from a typestore's classes."""

    def __init__(self, types: Any) -> None:
        self.t = types

    def time(self, when: int) -> Any:
        sec, nanosec = divmod(when, 1_000_000_000)
        return self.t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)

    def header(self, when: int, frame: str) -> Any:
        return self.t["std_msgs/msg/Header"](stamp=self.time(when), frame_id=frame)

    def quaternion(self, theta: float) -> Any:
        # A rotation by θ about z: (0, 0, sin θ/2, cos θ/2).
        half = 0.5 * float(theta)
        return self.t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)
        )

    def pose(self, x: float, y: float, theta: float) -> Any:
        point = self.t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)
        return self.t["geometry_msgs/msg/Pose"](position=point, orientation=self.quaternion(theta))

    def twist(self, v: float, omega: float) -> Any:
        vec = self.t["geometry_msgs/msg/Vector3"]
        return self.t["geometry_msgs/msg/Twist"](
            linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(omega))
        )

    def odometry(self, when: int, child: str, x: float, y: float, theta: float) -> Any:
        return self.t["nav_msgs/msg/Odometry"](
            header=self.header(when, ODOM),
            child_frame_id=child,
            pose=self.t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(x, y, theta), covariance=np.zeros(36)
            ),
            twist=self.t["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.twist(0.0, 0.0), covariance=np.zeros(36)
            ),
        )

    def twist_reading(self, when: int, v: float, omega: float, var: tuple[float, ...]) -> Any:
        return self.t["geometry_msgs/msg/TwistWithCovarianceStamped"](
            header=self.header(when, BASE_LINK),
            twist=self.t["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.twist(v, omega), covariance=_covariance6(var, False)
            ),
        )

    def pose_reading(
        self, when: int, x: float, y: float, theta: float, var: tuple[float, ...]
    ) -> Any:
        return self.t["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(when, ODOM),
            pose=self.t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(x, y, theta), covariance=_covariance6(var, True)
            ),
        )

    def pose_stamped(self, when: int, x: float, y: float, theta: float) -> Any:
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=self.header(when, ODOM), pose=self.pose(x, y, theta)
        )

    def path(self, ns: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> Any:
        poses = [
            self.pose_stamped(int(w), a, b, c) for w, a, b, c in zip(ns, x, y, theta, strict=True)
        ]
        return self.t["nav_msgs/msg/Path"](header=self.header(int(ns[0]), ODOM), poses=poses)

    def joint_state(self, when: int, tau_r: float, tau_l: float) -> Any:
        empty = np.zeros(0)
        return self.t["sensor_msgs/msg/JointState"](
            header=self.header(when, BASE_LINK),
            name=list(WHEEL_JOINTS),
            position=empty,
            velocity=empty,
            effort=np.array([tau_r, tau_l], dtype=float),
        )

    def tf(self, when: int, frames: tuple[tuple[str, float, float, float], ...]) -> Any:
        transforms = []
        for child, x, y, theta in frames:
            translation = self.t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0)
            transform = self.t["geometry_msgs/msg/Transform"](
                translation=translation, rotation=self.quaternion(theta)
            )
            transforms.append(
                self.t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(when, ODOM), child_frame_id=child, transform=transform
                )
            )
        return self.t["tf2_msgs/msg/TFMessage"](transforms=transforms)


# ----------------------------------------------------------------------------- reading

POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/PoseStamped",
)
"""Message types a pose topic may have (:func:`read_series`)."""

TWIST_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/TwistWithCovarianceStamped",
    "geometry_msgs/msg/TwistStamped",
)
"""Message types a twist topic may have (:func:`read_series`)."""

ROLES = {"pose": POSE_TYPES, "twist": TWIST_TYPES}


@dataclass(frozen=True)
class BagSeries:
    """The messages of one topic of a bag as arrays, in the order they were logged.

    Attributes
    ----------
    topic, msgtype : str
    role : {"pose", "twist"}
        What was read: ``values`` holds (x, y, θ) for a pose, (v, ω) for a twist.
    stamp_ns : ndarray of int64, shape (n,)
        ``header.stamp`` of each message, ns of ROS time.
    log_ns : ndarray of int64, shape (n,)
        When the bag logged it, ns.
    values : ndarray, shape (n, 3) or (n, 2)
        Pose: x, y (m), θ = the yaw of the orientation (rad, in [-π, π]); twist: the
        linear x (m/s) and angular z (rad/s) of the twist, in the message's own frame (the
        child frame of an Odometry).
    variances : ndarray, same shape as ``values``
        The covariance's diagonal entries for those components (x, y, yaw: entries 0, 7,
        35; linear x, angular z: 0, 35); NaN for a type without covariance.
    """

    topic: str
    msgtype: str
    role: str
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    values: np.ndarray
    variances: np.ndarray


def read_series(bag: str | os.PathLike, topics: dict[str, str]) -> dict[str, BagSeries]:
    """Read pose and twist topics of a ROS 2 bag (an ``.mcap`` or ``.db3`` file, or a
    rosbag2 directory) into arrays.

    Parameters
    ----------
    bag : path
    topics : dict
        Topic name → role, ``"pose"`` (a type of :data:`POSE_TYPES`) or ``"twist"`` (of
        :data:`TWIST_TYPES`).

    Returns
    -------
    dict
        Topic name → :class:`BagSeries`.

    Raises
    ------
    InputError
        ``rosbags`` is not installed; the bag is missing, not a bag, truncated or damaged,
        or holds no messages; a topic is not in it, has no messages, or has a type its
        role does not allow.  The message names the bag, the topic and what is allowed.
    """
    require_rosbags()
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.typesys import Stores, get_typestore

    for topic, role in topics.items():
        if role not in ROLES:
            raise InputError(f"topic {topic}: unknown role {role!r}; roles: pose, twist")
    path = Path(bag)
    if not path.exists():
        raise InputError(f"{path}: no such bag (give an .mcap or .db3 file or a bag directory)")
    store = get_typestore(Stores.ROS2_JAZZY)
    try:
        with Reader(path) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            if reader.message_count == 0:
                raise InputError(f"{path}: the bag holds no messages")
            for topic, role in topics.items():
                _check_topic(path, topic, role, types)
            wanted = [c for c in reader.connections if c.topic in topics]
            rows: dict[str, list[tuple[int, int, tuple[float, ...], tuple[float, ...]]]] = {
                topic: [] for topic in topics
            }
            for conn, when, raw in reader.messages(connections=wanted):
                try:
                    message = store.deserialize_cdr(raw, conn.msgtype)
                except Exception as exc:  # a damaged payload: any failure of the decoder
                    raise InputError(
                        f"{path}: topic {conn.topic}: message {len(rows[conn.topic]) + 1} "
                        f"cannot be decoded as {conn.msgtype} ({type(exc).__name__}: {exc})"
                    ) from None
                rows[conn.topic].append(_extract(message, conn.msgtype, topics[conn.topic], when))
    except ReaderError as exc:
        raise InputError(f"{path}: not a readable ROS 2 bag ({exc})") from None
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    series = {}
    for topic, role in topics.items():
        found = rows[topic]
        if not found:
            raise InputError(f"{path}: topic {topic} holds no messages")
        stamp, log, values, variances = zip(*found, strict=True)
        series[topic] = BagSeries(
            topic=topic,
            msgtype=types[topic],
            role=role,
            stamp_ns=np.array(stamp, dtype=np.int64),
            log_ns=np.array(log, dtype=np.int64),
            values=np.array(values, dtype=float),
            variances=np.array(variances, dtype=float),
        )
    return series


def _check_topic(path: Path, topic: str, role: str, types: dict[str, str]) -> None:
    """InputError unless the bag has ``topic`` with a type that ``role`` allows."""
    if topic not in types:
        held = sorted(types)
        shown = ", ".join(held[:8]) + (f" and {len(held) - 8} more" if len(held) > 8 else "")
        raise InputError(f"{path}: no topic {topic}; the bag has {shown or 'no topics'}")
    if types[topic] not in ROLES[role]:
        raise InputError(
            f"{path}: topic {topic} is {types[topic]}; a {role} topic must be one of "
            f"{', '.join(ROLES[role])}"
        )


def _extract(
    message: Any, msgtype: str, role: str, when: int
) -> tuple[int, int, tuple[float, ...], tuple[float, ...]]:
    """(header stamp ns, log ns, values, variances) of one message (see BagSeries)."""
    stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
    nan = math.nan
    if role == "pose":
        if msgtype == "geometry_msgs/msg/PoseStamped":
            pose, cov = message.pose, None
        else:  # Odometry and PoseWithCovarianceStamped hold a PoseWithCovariance
            pose, cov = message.pose.pose, message.pose.covariance
        q = pose.orientation
        # The yaw of a general unit quaternion (z-y-x Euler angles).
        theta = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        values: tuple[float, ...] = (pose.position.x, pose.position.y, theta)
        variances: tuple[float, ...] = (nan, nan, nan) if cov is None else (cov[0], cov[7], cov[35])
    else:
        if msgtype == "geometry_msgs/msg/TwistStamped":
            twist, cov = message.twist, None
        else:
            twist, cov = message.twist.twist, message.twist.covariance
        values = (twist.linear.x, twist.angular.z)
        variances = (nan, nan) if cov is None else (cov[0], cov[35])
    return stamp, when, values, tuple(float(v) for v in variances)
