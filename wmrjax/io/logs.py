"""Logged runs of a robot: the documented log, CSV and ROS bags in and out, and logs
made from the simulator with stated noise.

A `RobotLog` is what a run of the real robot leaves: times, the pose of the axle
midpoint M, the wheel speeds and the applied torques, and the target if it was
logged. `read_csv`/`write_csv` keep it as one row per sample under the header
`CSV_COLUMNS` (plus `TARGET_COLUMNS` when the target is logged); `read_bag` reads
it from a ROS 1 or ROS 2 bag (odometry or a stamped pose, and joint states), and
`write_bag` writes one. `log_from_trajectory` makes one from a simulated
`wmrjax.Trajectory`, sampled at a logging rate with the noise of `LogNoise`.

ROS bags need the optional dependency rosbags (`pip install "wmrjax[robot]"`).
"""

import csv
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

# the CSV header: t s, x m, y m, theta rad, wheel speeds rad/s, torques N·m (right, left)
CSV_COLUMNS = ("t", "x", "y", "theta", "wheel_speed_r", "wheel_speed_l", "torque_r", "torque_l")
TARGET_COLUMNS = ("target_x", "target_y")  # m, optional

POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
JOINT_STATE = "sensor_msgs/msg/JointState"
RIGHT_JOINT, LEFT_JOINT = "wheel_right_joint", "wheel_left_joint"
ODOM_FRAME, BASE_FRAME = "odom", "base_link"  # the frames write_bag names
SLOWEST_STEP = 1.0  # s: a median step between samples this long or longer is taken for ms


class RobotLog(NamedTuple):
    """A logged run of the robot, N ≥ 2 samples (NumPy float64 arrays).

    Attributes:
        t: (N,) s, strictly increasing.
        pose: (N, 3) (x_M m, y_M m, θ rad), the axle midpoint M and the heading,
            θ unwrapped (continuous, as np.unwrap leaves it).
        wheel_speed: (N, 2) rad/s, (φ̇_R, φ̇_L).
        torque: (N, 2) N·m, (τ_R, τ_L), the applied torques.
        target: (N, 2) m, the target point, or None if it was not logged.
    """

    t: np.ndarray
    pose: np.ndarray
    wheel_speed: np.ndarray
    torque: np.ndarray
    target: np.ndarray | None = None

    def check(self, lines=None) -> "RobotLog":
        """The log itself; ValueError naming the first field whose shape is wrong, that
        is not finite, a t that does not increase or looks like milliseconds (a median
        step of `SLOWEST_STEP` or more), or a θ that jumps by more than π.

        lines: (N,) the file line of each sample (a CSV's, header = line 1), named in
        the errors in place of the sample's 0-based index; None: the index.
        """
        t = np.asarray(self.t)
        if t.ndim != 1 or t.shape[0] < 2:
            raise ValueError(f"log.t must have shape (N,) with N >= 2, got {t.shape}")
        n = t.shape[0]

        def at(i: int) -> str:
            return f"sample {i}" if lines is None else f"line {lines[i]}"

        shapes = {"t": (n,), "pose": (n, 3), "wheel_speed": (n, 2), "torque": (n, 2)}
        if self.target is not None:
            shapes["target"] = (n, 2)
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name))
            if value.shape != shape:
                raise ValueError(f"log.{name} must have shape {shape}, got {value.shape}")
            bad = ~np.isfinite(value).reshape(n, -1).all(axis=1)
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"log.{name} must be finite; {at(i)} is {value[i].tolist()}")
        steps = np.diff(t)
        if not (steps > 0).all():
            i = int(np.argmax(steps <= 0))
            raise ValueError(
                f"log.t must be strictly increasing; t = {t[i + 1]} s at {at(i + 1)} "
                f"follows t = {t[i]} s at {at(i)}"
            )
        if np.median(steps) >= SLOWEST_STEP:
            raise ValueError(
                f"log.t looks like milliseconds (its median step is {np.median(steps):g}): "
                f"t must be in seconds, its samples less than {SLOWEST_STEP:g} s apart"
            )
        turns = np.abs(np.diff(np.asarray(self.pose)[:, 2]))
        if (turns > math.pi).any():
            i = int(np.argmax(turns > math.pi))
            raise ValueError(
                f"log.pose θ must be unwrapped (np.unwrap); it jumps by {turns[i]} rad "
                f"from {at(i)} to {at(i + 1)}"
            )
        return self

    @property
    def sample_step(self) -> float:
        """s, the median interval between samples."""
        return float(np.median(np.diff(self.t)))


def _log(t, pose, wheel_speed, torque, target=None, lines=None) -> RobotLog:
    """A checked `RobotLog` of float64 arrays, θ unwrapped; lines: as `RobotLog.check`."""
    pose = np.array(pose, np.float64)
    pose[:, 2] = np.unwrap(pose[:, 2])
    log = RobotLog(
        np.asarray(t, np.float64),
        pose,
        np.asarray(wheel_speed, np.float64),
        np.asarray(torque, np.float64),
        None if target is None else np.asarray(target, np.float64),
    )
    return log.check(lines)


def read_csv(path) -> RobotLog:
    """The `RobotLog` in a CSV file: a header naming `CSV_COLUMNS` (units: s, m, m, rad,
    rad/s, rad/s, N·m, N·m) and, if the target was logged, `TARGET_COLUMNS` (m), in
    any order, then one row per sample. Other columns are ignored; θ is unwrapped.
    Blank lines are skipped; every error names the file's line (the header's is 1)."""
    with open(path, newline="") as file:
        reader = csv.reader(file)
        numbered = [(reader.line_num, row) for row in reader if row]
    header = [name.strip() for name in numbered[0][1]] if numbered else []
    data = numbered[1:]
    missing = [name for name in CSV_COLUMNS if name not in header]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {', '.join(missing)}; the header needs "
            f"{','.join(CSV_COLUMNS)} (and {','.join(TARGET_COLUMNS)} for a target)"
        )
    with_target = [name in header for name in TARGET_COLUMNS]
    if any(with_target) and not all(with_target):
        raise ValueError(f"{path}: a target needs both columns {', '.join(TARGET_COLUMNS)}")
    names = CSV_COLUMNS + TARGET_COLUMNS if all(with_target) else CSV_COLUMNS
    repeated = [name for name in names if header.count(name) > 1]
    if repeated:
        raise ValueError(f"{path}: column(s) {', '.join(repeated)} appear more than once")
    for line, row in data:
        if len(row) != len(header):
            raise ValueError(f"{path}: line {line} has {len(row)} fields, the header {len(header)}")
    columns = {name: _column(path, data, header.index(name), name) for name in names}

    def pair(a: str, b: str) -> np.ndarray:
        return np.stack([columns[a], columns[b]], axis=1)

    pose = np.stack([columns["x"], columns["y"], columns["theta"]], axis=1)
    target = pair(*TARGET_COLUMNS) if all(with_target) else None
    lines = [line for line, _ in data]
    try:
        return _log(
            columns["t"],
            pose,
            pair("wheel_speed_r", "wheel_speed_l"),
            pair("torque_r", "torque_l"),
            target,
            lines,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _column(path, numbered: list[tuple[int, list[str]]], index: int, name: str) -> np.ndarray:
    """The numbers in field `index` (column `name`) of the (line, row) pairs."""
    values = []
    for line, row in numbered:
        try:
            values.append(float(row[index]))
        except ValueError:
            raise ValueError(
                f"{path}: line {line}, column {name}: {row[index]!r} is not a number"
            ) from None
    return np.array(values, np.float64)


def write_csv(log: RobotLog, path) -> None:
    """Write `log` as `read_csv` reads it; floats as their shortest exact repr."""
    log.check()
    parts = [log.t[:, None], log.pose, log.wheel_speed, log.torque]
    header = list(CSV_COLUMNS)
    if log.target is not None:
        parts.append(log.target)
        header += TARGET_COLUMNS
    table = np.concatenate([np.asarray(part, np.float64) for part in parts], axis=1)
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(header)
        writer.writerows([repr(value) for value in row] for row in table.tolist())


def _need_rosbags() -> None:
    try:
        import rosbags  # noqa: F401
    except ImportError as error:
        raise ImportError(
            'ROS bags need the optional dependency rosbags: pip install "wmrjax[robot]"'
        ) from error


def _pick_topic(topics: dict[str, str], topic: str | None, types, option: str) -> str:
    """`topic` if the bag has it with one of `types`; if None, the bag's one such topic."""
    kinds = " or ".join(types)
    if topic is not None:
        if topics.get(topic) not in types:
            raise ValueError(
                f"{option}={topic!r} is no {kinds} topic of the bag; its topics: {topics}"
            )
        return topic
    candidates = sorted(name for name, msgtype in topics.items() if msgtype in types)
    if len(candidates) != 1:
        raise ValueError(
            f"{option}: the bag has {len(candidates)} {kinds} topics {candidates}, not one; "
            f"name it (the bag's topics: {topics})"
        )
    return candidates[0]


def _stamp_ns(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def _pose_sample(msg, msgtype: str) -> tuple[float, float, float]:
    """(x m, y m, yaw rad) of an Odometry's pose.pose or a PoseStamped's pose."""
    pose = msg.pose.pose if msgtype == "nav_msgs/msg/Odometry" else msg.pose
    q = pose.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
    return pose.position.x, pose.position.y, yaw


def _joint_sample(msg, topic: str, joints: tuple[str, str]) -> tuple[list, list]:
    """([φ̇_R, φ̇_L] rad/s, [τ_R, τ_L] N·m) of a JointState, picked by joint name."""
    missing = [name for name in joints if name not in msg.name]
    if missing:
        raise ValueError(
            f"{topic}: no joint(s) {', '.join(missing)} in its JointState; "
            f"the joints there: {list(msg.name)} (set right_joint / left_joint)"
        )
    picked = [msg.name.index(name) for name in joints]
    for field in ("velocity", "effort"):
        if len(getattr(msg, field)) != len(msg.name):
            raise ValueError(
                f"{topic}: a JointState has {len(getattr(msg, field))} {field} values "
                f"for its {len(msg.name)} joints"
            )
    return [msg.velocity[i] for i in picked], [msg.effort[i] for i in picked]


def read_bag(
    path,
    *,
    pose_topic: str | None = None,
    joint_topic: str | None = None,
    right_joint: str = RIGHT_JOINT,
    left_joint: str = LEFT_JOINT,
) -> RobotLog:
    """The `RobotLog` in a ROS 1 bag (a .bag file) or a ROS 2 bag (its directory,
    sqlite3 or mcap storage), on the pose samples' header stamps.

    The pose comes from `pose_topic` (nav_msgs/Odometry: pose.pose, or
    geometry_msgs/PoseStamped: pose; yaw from the quaternion), the wheel speeds
    (velocity, rad/s) and torques (effort, N·m) from the sensor_msgs/JointState of
    `joint_topic`, the joints picked by name; a topic left None is the bag's only one
    of its type. Wheel speeds and torques are interpolated linearly onto the pose
    stamps; only pose samples inside the JointState stamps' span are kept, and t is
    measured from the first of them. No target is read (target None).
    """
    _need_rosbags()
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    # the default typestore only serves ROS 2 bags that carry no message definitions
    try:
        reader = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except AnyReaderError as exc:
        raise ValueError(
            f"{path}: not a ROS 1 .bag or a ROS 2 bag that rosbags reads ({exc})"
        ) from None
    try:
        topics = {connection.topic: connection.msgtype for connection in reader.connections}
        pose_topic = _pick_topic(topics, pose_topic, POSE_TYPES, "pose_topic")
        joint_topic = _pick_topic(topics, joint_topic, (JOINT_STATE,), "joint_topic")
        wanted = [c for c in reader.connections if c.topic in (pose_topic, joint_topic)]
        pose_ns, poses, joint_ns, speeds, torques = [], [], [], [], []
        for connection, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == pose_topic:
                pose_ns.append(_stamp_ns(msg.header))
                poses.append(_pose_sample(msg, connection.msgtype))
            else:
                speed, torque = _joint_sample(msg, joint_topic, (right_joint, left_joint))
                joint_ns.append(_stamp_ns(msg.header))
                speeds.append(speed)
                torques.append(torque)
    finally:
        reader.close()
    if len(joint_ns) < 2:
        raise ValueError(f"{joint_topic}: {len(joint_ns)} JointState messages; need >= 2")
    pose_ns, poses = _by_stamp(pose_ns, poses)
    joint_ns, speeds, torques = _by_stamp(joint_ns, speeds, torques)
    if not (np.diff(joint_ns) > 0).all():
        raise ValueError(f"{joint_topic}: two JointState messages have the same stamp")
    inside = (pose_ns >= joint_ns[0]) & (pose_ns <= joint_ns[-1])
    if inside.sum() < 2:
        raise ValueError(
            f"{pose_topic}: {inside.sum()} pose samples inside the span of the stamps of "
            f"{joint_topic}; need >= 2"
        )
    start = pose_ns[inside][0]
    t = (pose_ns[inside] - start) * 1e-9  # integer ns first: no precision lost to epoch stamps
    joint_t = (joint_ns - start) * 1e-9

    def on_pose_times(values: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t, joint_t, values[:, k]) for k in range(2)], axis=1)

    return _log(t, poses[inside], on_pose_times(speeds), on_pose_times(torques))


def _by_stamp(stamps: list[int], *samples: list) -> tuple[np.ndarray, ...]:
    """The stamps (int64 ns) in increasing order and the samples (float64) in theirs."""
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps, np.int64)[order], *(np.asarray(x, np.float64)[order] for x in samples)


def write_bag(
    log: RobotLog,
    path,
    *,
    version: int = 2,
    storage: str = "sqlite3",
    pose_topic: str = "/odom",
    joint_topic: str = "/joint_states",
    right_joint: str = RIGHT_JOINT,
    left_joint: str = LEFT_JOINT,
) -> None:
    """Write `log` as a ROS bag that `read_bag` reads: per sample one nav_msgs/Odometry
    on `pose_topic` (the pose; twist and covariances 0) and one sensor_msgs/JointState
    on `joint_topic` (velocity and effort of the two joints, no position), stamped t
    (s, ≥ 0). version 1: a ROS 1 .bag file (Noetic types); version 2: a ROS 2 bag
    directory (Humble types) with storage "sqlite3" or "mcap". The target is not
    written. The path must not exist.
    """
    log.check()
    if version not in (1, 2):
        raise ValueError(f"version must be 1 (ROS 1) or 2 (ROS 2), got {version!r}")
    if storage not in ("sqlite3", "mcap"):
        raise ValueError(f'storage must be "sqlite3" or "mcap" (ROS 2 bags), got {storage!r}')
    if version == 1 and Path(path).suffix != ".bag":
        raise ValueError(f"a ROS 1 bag is a .bag file, got path {str(path)!r}")
    if log.t[0] < 0:
        raise ValueError(f"log.t must be >= 0 s to be ROS stamps, got t[0] = {log.t[0]} s")
    if Path(path).exists():
        raise FileExistsError(f"{path} exists; write_bag writes new bags only")
    _need_rosbags()
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    if version == 1:
        store = get_typestore(Stores.ROS1_NOETIC)
        writer, serialize = Writer1(path), store.serialize_ros1
    else:
        store = get_typestore(Stores.ROS2_HUMBLE)
        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer = Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
        serialize = store.serialize_cdr
    stamps = np.round(np.asarray(log.t, np.float64) * 1e9).astype(np.int64)
    with writer:
        odometry = writer.add_connection(pose_topic, POSE_TYPES[0], typestore=store)
        joints = writer.add_connection(joint_topic, JOINT_STATE, typestore=store)
        for i, ns in enumerate(stamps.tolist()):
            seq = i if version == 1 else None  # ROS 1 headers count their messages
            message = _odometry(store.types, _header(store.types, ns, ODOM_FRAME, seq), log.pose[i])
            writer.write(odometry, ns, serialize(message, POSE_TYPES[0]))
            header = _header(store.types, ns, BASE_FRAME, seq)
            message = store.types[JOINT_STATE](
                header=header,
                name=[right_joint, left_joint],
                position=np.zeros(0),
                velocity=np.array(log.wheel_speed[i], np.float64),
                effort=np.array(log.torque[i], np.float64),
            )
            writer.write(joints, ns, serialize(message, JOINT_STATE))


def _header(types, ns: int, frame: str, seq: int | None = None):
    """A std_msgs/Header stamped `ns` (ns since the epoch) in `frame`; seq: ROS 1's count."""
    stamp = types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    counted = {} if seq is None else {"seq": seq}
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **counted)


def _odometry(types, header, pose):
    """A nav_msgs/Odometry at `pose` (x m, y m, θ rad), its twist and covariances 0."""
    x, y, theta = (float(v) for v in pose)
    zero = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    position = types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0)
    orientation = types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2)
    )
    return types[POSE_TYPES[0]](
        header=header,
        child_frame_id=BASE_FRAME,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](position=position, orientation=orientation),
            covariance=np.zeros(36),
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
            covariance=np.zeros(36),
        ),
    )


class LogNoise(NamedTuple):
    """The measurement noise `log_from_trajectory` adds (Gaussian, independent per
    sample and component; 0 turns a term off).

    Attributes:
        pose_m: m, the standard deviation of the error on x_M and on y_M.
        heading_rad: rad, the standard deviation of the error on θ.
        wheel_speed_rel: the standard deviation n of a relative error on each wheel
            speed: φ̇ is logged as φ̇·(1 + n·ε), ε standard normal.
        torque_step: N·m, the resolution of the torques: each is rounded to the
            nearest multiple of it (0: not rounded).
    """

    pose_m: float = 0.01
    heading_rad: float = 0.01
    wheel_speed_rel: float = 0.01
    torque_step: float = 0.01

    def check(self) -> None:
        """Raise ValueError naming the first field that is not a finite number >= 0."""
        for name, value in zip(self._fields, self, strict=True):
            if not (_is_finite(value) and value >= 0):
                raise ValueError(f"noise.{name} must be a finite number >= 0, got {value!r}")


def _is_finite(value) -> bool:
    """value is a finite real number (a bool or a string is none)."""
    if isinstance(value, bool | str):
        return False
    try:
        return math.isfinite(value)
    except TypeError:
        return False


def log_from_trajectory(
    trajectory,
    *,
    rate: float = 100.0,
    noise: LogNoise = LogNoise(),
    seed: int = 0,
) -> RobotLog:
    """The `RobotLog` a logger at `rate` Hz would keep of one simulated
    `wmrjax.Trajectory`: every k-th step, k = 1/(rate·dt), with the noise of
    `noise` drawn from np.random.default_rng(seed); the target is logged exactly.

    ValueError if the trajectory is a batch, diverged, or if 1/rate is not a whole
    multiple of its step dt.
    """
    noise.check()
    t = np.asarray(trajectory.t, np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(
            f"log_from_trajectory takes one rollout (trajectory.t of shape (N,), N >= 2), "
            f"got trajectory.t of shape {t.shape}; pick one of a batch first"
        )
    if bool(np.asarray(trajectory.diverged)):
        raise ValueError(
            f"the trajectory diverged (t_diverged = {float(trajectory.t_diverged)} s): "
            "a log of a diverged run is not a log"
        )
    if not (_is_finite(rate) and rate > 0):
        raise ValueError(f"rate must be a finite number of Hz > 0, got {rate!r}")
    dt = (t[-1] - t[0]) / (t.shape[0] - 1)
    steps = 1 / (rate * dt)
    k = round(steps)
    if k < 1 or abs(steps - k) > 1e-9 * steps:
        raise ValueError(
            f"1/rate = {1 / rate} s must be a whole multiple of the trajectory's step "
            f"dt = {dt} s (rate = {rate} Hz)"
        )
    kept = np.arange(0, t.shape[0], k)
    rng = np.random.default_rng(seed)
    pose = np.array(trajectory.pose, np.float64)[kept]
    pose[:, :2] += noise.pose_m * rng.standard_normal((kept.size, 2))
    pose[:, 2] += noise.heading_rad * rng.standard_normal(kept.size)
    wheel_speed = np.array(trajectory.wheel_speed, np.float64)[kept]
    wheel_speed *= 1 + noise.wheel_speed_rel * rng.standard_normal(wheel_speed.shape)
    torque = np.array(trajectory.torque, np.float64)[kept]
    if noise.torque_step > 0:
        torque = np.round(torque / noise.torque_step) * noise.torque_step
    return _log(t[kept], pose, wheel_speed, torque, np.array(trajectory.target, np.float64)[kept])
