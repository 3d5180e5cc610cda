"""Robot logs as ROS 1 or ROS 2 bags: odometry or a stamped pose, and joint states.

ROS bags need the optional dependency rosbags (`pip install "wmrjax[robot]"`).
"""

import math
from pathlib import Path

import numpy as np

from wmrjax.io.robot_log import RobotLog

POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
JOINT_STATE = "sensor_msgs/msg/JointState"
RIGHT_JOINT, LEFT_JOINT = "wheel_right_joint", "wheel_left_joint"
ODOM_FRAME, BASE_FRAME = "odom", "base_link"  # the frames write_bag names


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

    return RobotLog.of(t, poses[inside], on_pose_times(speeds), on_pose_times(torques))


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
