import math
import sys

import numpy as np
import pytest

import wmrjax as w
from wmrjax.io.csv_log import CSV_COLUMNS, read_csv, write_csv
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.ros_bag import read_bag, write_bag
from wmrjax.io.simulated_log import LogNoise, log_from_trajectory


def sample_log(n=40, with_target=True) -> RobotLog:
    """A log whose heading turns 0.18 rad a sample (past 2π for n = 40), with awkward floats."""
    rng = np.random.default_rng(1)
    t = 0.02 * np.arange(n) + 0.1
    pose = np.stack([np.sin(t) / 3, 0.7 * t, 0.18 * np.arange(n)], axis=1)
    target = pose[:, :2] + 0.5 if with_target else None
    return RobotLog(t, pose, rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), target).check()


def assert_logs_equal(a: RobotLog, b: RobotLog, atol=0.0):
    for name in RobotLog._fields:
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=name)


def test_csv_round_trip_is_exact(tmp_path):
    for with_target in (True, False):
        log = sample_log(with_target=with_target)
        write_csv(log, tmp_path / "run.csv")
        back = read_csv(tmp_path / "run.csv")
        assert_logs_equal(back, log)
        assert back.t.dtype == np.float64 and back.pose.shape == (40, 3)


def test_csv_columns_in_any_order_and_extra_columns_ignored(tmp_path):
    log = sample_log(n=5)
    columns = dict(
        zip(CSV_COLUMNS, [log.t, *log.pose.T, *log.wheel_speed.T, *log.torque.T], strict=True)
    )
    order = ["torque_l", "note", "theta", "t", "y", "x", "battery", "wheel_speed_l"]
    order += ["wheel_speed_r", "torque_r"]
    lines = [" , ".join(order)]  # spaces around the names are allowed
    for i in range(5):
        cells = {"note": "ok", "battery": "12.1"} | {
            k: repr(float(v[i])) for k, v in columns.items()
        }
        lines.append(",".join(cells[name] for name in order))
    (tmp_path / "run.csv").write_text("\n".join(lines) + "\n")
    back = read_csv(tmp_path / "run.csv")
    assert_logs_equal(back, log._replace(target=None))
    assert back.sample_step == pytest.approx(0.02)


def test_csv_missing_column_is_named(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("t,x,y,theta,wheel_speed_r,torque_r,torque_l\n0,0,0,0,0,0,0\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) wheel_speed_l;.*t,x,y,theta,"):
        read_csv(path)
    path.write_text(",".join(CSV_COLUMNS) + ",target_x\n" + ",".join("0" * 9) + "\n")
    with pytest.raises(ValueError, match="target needs both columns target_x, target_y"):
        read_csv(path)
    path.write_text(",".join(CSV_COLUMNS) + "\n0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,fast\n")
    with pytest.raises(ValueError, match="line 3, column torque_l: 'fast' is not a number"):
        read_csv(path)


def test_csv_errors_name_the_file_line(tmp_path):
    """Header = line 1; a blank line counts, as an editor shows it."""
    path = tmp_path / "run.csv"
    log = sample_log(n=6, with_target=False)
    rows = np.column_stack([log.t, log.pose, log.wheel_speed, log.torque]).tolist()
    text = [",".join(repr(v) for v in row) for row in rows]

    def write(lines):
        path.write_text("\n".join([",".join(CSV_COLUMNS), *lines]) + "\n")

    nan = list(text)
    nan[4] = nan[4].replace(repr(rows[4][4]), "nan")  # the 5th sample's wheel_speed_r
    write([*nan[:2], "", *nan[2:]])  # a blank line 4: the 5th sample is line 7
    with pytest.raises(ValueError, match=r"run.csv: log.wheel_speed must be finite; line 7 is"):
        read_csv(path)
    empty = list(text)
    empty[3] = ",".join(empty[3].split(",")[:-1] + [""])
    write(["", *empty])  # the 4th sample is line 6
    with pytest.raises(ValueError, match=r"line 6, column torque_l: '' is not a number"):
        read_csv(path)
    write([*text[:2], text[2] + ",1.0", *text[3:]])
    with pytest.raises(ValueError, match="line 4 has 9 fields, the header 8"):
        read_csv(path)
    write([*text[:3], text[1], *text[4:]])  # the 4th sample (line 5) repeats the 2nd's t
    with pytest.raises(ValueError, match=r"t = 0\.12\d* s at line 5 follows t = 0\.14 s at line 4"):
        read_csv(path)


def test_times_in_milliseconds_are_named(tmp_path):
    log = sample_log(n=6)
    in_ms = log._replace(t=1000 * log.t)  # a 20 ms step logged as 20
    with pytest.raises(ValueError, match="log.t looks like milliseconds .*: t must be in seconds"):
        in_ms.check()
    lines = [",".join(CSV_COLUMNS)]
    rows = np.column_stack([in_ms.t, in_ms.pose, in_ms.wheel_speed, in_ms.torque]).tolist()
    lines += [",".join(repr(v) for v in row) for row in rows]
    (tmp_path / "run.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="run.csv: log.t looks like milliseconds"):
        read_csv(tmp_path / "run.csv")
    log._replace(t=0.99 * np.arange(6)).check()  # slower than 1 Hz is not a log in ms


def test_csv_unwraps_the_heading(tmp_path):
    log = sample_log(n=30, with_target=False)
    wrapped = log._replace(pose=log.pose.copy())
    wrapped.pose[:, 2] = np.angle(np.exp(1j * log.pose[:, 2]))  # in (-π, π]
    lines = [",".join(CSV_COLUMNS)]
    lines += [
        ",".join(repr(v) for v in row)
        for row in np.column_stack([log.t, wrapped.pose, log.wheel_speed, log.torque]).tolist()
    ]
    (tmp_path / "run.csv").write_text("\n".join(lines) + "\n")
    np.testing.assert_allclose(read_csv(tmp_path / "run.csv").pose[:, 2], log.pose[:, 2])


def test_check_names_the_bad_field():
    log = sample_log(n=6)
    t = log.t.copy()
    t[3] = t[2]
    increasing = r"log.t must be strictly increasing; t = 0\.14\d* s at sample 3 follows t = 0\.14"
    with pytest.raises(ValueError, match=increasing):
        log._replace(t=t).check()
    with pytest.raises(ValueError, match=r"log.torque must have shape \(6, 2\)"):
        log._replace(torque=log.torque[:, :1]).check()
    speed = log.wheel_speed.copy()
    speed[4, 1] = np.nan
    with pytest.raises(ValueError, match="log.wheel_speed must be finite; sample 4"):
        log._replace(wheel_speed=speed).check()
    pose = log.pose.copy()
    pose[3:, 2] += 2 * math.pi
    with pytest.raises(ValueError, match="θ must be unwrapped"):
        log._replace(pose=pose).check()
    with pytest.raises(ValueError, match="N >= 2"):
        RobotLog(log.t[:1], log.pose[:1], log.wheel_speed[:1], log.torque[:1]).check()


def test_write_csv_rejects_non_increasing_t(tmp_path):
    log = sample_log(n=4)
    with pytest.raises(ValueError, match="strictly increasing"):
        write_csv(log._replace(t=log.t[::-1].copy()), tmp_path / "run.csv")


@pytest.mark.parametrize(
    ("version", "storage", "name"),
    [(2, "sqlite3", "ros2_sqlite"), (2, "mcap", "ros2_mcap"), (1, "sqlite3", "ros1.bag")],
)
def test_bag_round_trip(tmp_path, version, storage, name):
    log = sample_log()
    path = tmp_path / name
    write_bag(log, path, version=version, storage=storage)
    back = read_bag(path)
    # t from the first stamp; θ through a quaternion and back, unwrapped past π again
    assert back.pose[-1, 2] > 2 * math.pi
    assert_logs_equal(back, log._replace(t=log.t - log.t[0], target=None), atol=1e-9)


def test_bag_topics_and_joints_by_name(tmp_path):
    log = sample_log(n=8)
    path = tmp_path / "bag"
    write_bag(
        log,
        path,
        pose_topic="/robot/odom",
        joint_topic="/robot/joints",
        right_joint="r",
        left_joint="l",
    )
    back = read_bag(path, right_joint="r", left_joint="l")  # topics found by their types
    np.testing.assert_allclose(back.torque, log.torque, atol=1e-12)
    swapped = read_bag(path, pose_topic="/robot/odom", right_joint="l", left_joint="r")
    np.testing.assert_allclose(swapped.wheel_speed, log.wheel_speed[:, ::-1], atol=1e-12)
    with pytest.raises(ValueError, match=r"no joint\(s\) wheel_right_joint.*\['r', 'l'\]"):
        read_bag(path, left_joint="l")
    with pytest.raises(ValueError, match="pose_topic='/odom' is no nav_msgs/msg/Odometry or"):
        read_bag(path, pose_topic="/odom", right_joint="r", left_joint="l")


def test_bag_joint_states_interpolated_onto_pose_stamps(tmp_path):
    """Stamped poses, and joint states at 1/3 of their rate starting later: the log keeps
    the poses inside the joint states' span and interpolates speeds and torques linearly."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from wmrjax.io.ros_bag import _header

    store = get_typestore(Stores.ROS2_HUMBLE)
    types, path = store.types, tmp_path / "bag"
    pose_ns = np.arange(20) * 10_000_000 + 1_700_000_000 * 10**9  # 100 Hz at an epoch stamp
    joint_ns = pose_ns[2::3]
    with Writer(path, version=Writer.VERSION_LATEST) as writer:
        poses = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        joints = writer.add_connection("/joints", "sensor_msgs/msg/JointState", typestore=store)
        for ns in pose_ns.tolist():
            msg = types["geometry_msgs/msg/PoseStamped"](
                header=_header(types, ns, "map"),
                pose=types["geometry_msgs/msg/Pose"](
                    position=types["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=0.0),
                    orientation=types["geometry_msgs/msg/Quaternion"](
                        x=0.0, y=0.0, z=math.sin(0.25), w=math.cos(0.25)
                    ),
                ),
            )
            writer.write(poses, ns, store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
        for ns in joint_ns.tolist():
            seconds = (ns - pose_ns[0]) * 1e-9
            msg = types["sensor_msgs/msg/JointState"](
                header=_header(types, ns, "base_link"),
                name=["wheel_left_joint", "wheel_right_joint"],
                position=np.zeros(0),
                velocity=np.array([-seconds, 3 * seconds]),
                effort=np.array([1.0, 2.0 + seconds]),
            )
            writer.write(joints, ns, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    log = read_bag(path)
    kept = (pose_ns - joint_ns[0]) * 1e-9
    kept = kept[(kept >= 0) & (pose_ns <= joint_ns[-1])]
    np.testing.assert_allclose(log.t, kept, atol=1e-12)
    seconds = log.t + 0.02  # the time since the first pose stamp
    np.testing.assert_allclose(log.wheel_speed, np.stack([3 * seconds, -seconds], 1), atol=1e-9)
    np.testing.assert_allclose(log.torque[:, 0], 2.0 + seconds, atol=1e-9)
    np.testing.assert_allclose(log.pose, np.broadcast_to([1.0, 2.0, 0.5], log.pose.shape))


def test_bag_topic_auto_detection_needs_one_candidate(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store, path = get_typestore(Stores.ROS2_HUMBLE), tmp_path / "bag"
    with Writer(path, version=Writer.VERSION_LATEST) as writer:
        for topic in ("/odom", "/odom_filtered"):
            writer.add_connection(topic, "nav_msgs/msg/Odometry", typestore=store)
        writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
    with pytest.raises(
        ValueError, match=r"3 nav_msgs.* topics \['/odom', '/odom_filtered', '/pose'"
    ):
        read_bag(path)
    with pytest.raises(ValueError, match=r"joint_topic: the bag has 0 sensor_msgs/msg/JointState"):
        read_bag(path, pose_topic="/pose")


def test_write_bag_options_are_checked(tmp_path):
    log = sample_log(n=3)
    with pytest.raises(ValueError, match="version must be 1"):
        write_bag(log, tmp_path / "a", version=3)
    with pytest.raises(ValueError, match="storage must be"):
        write_bag(log, tmp_path / "a", storage="db3")
    with pytest.raises(ValueError, match="a ROS 1 bag is a .bag file"):
        write_bag(log, tmp_path / "a", version=1)
    with pytest.raises(ValueError, match=r"log.t must be >= 0 s"):
        write_bag(log._replace(t=log.t - 1.0), tmp_path / "a")
    (tmp_path / "a").mkdir()
    with pytest.raises(FileExistsError):
        write_bag(log, tmp_path / "a")


@pytest.fixture(scope="module")
def short_run():
    return w.simulate(w.Gains.paper(), w.paper_scenario(), dt=1e-3, t_final=2.0)


def test_log_from_trajectory_samples_at_the_rate(short_run):
    log = log_from_trajectory(short_run, rate=100.0)
    assert log.t.shape == (201,) and log.pose.shape == (201, 3) and log.target.shape == (201, 2)
    np.testing.assert_allclose(log.t, 0.01 * np.arange(201), atol=1e-12)
    assert log.sample_step == pytest.approx(0.01)
    np.testing.assert_array_equal(log.target, np.asarray(short_run.target)[::10])  # no noise
    exact = log_from_trajectory(short_run, rate=250.0, noise=LogNoise(0.0, 0.0, 0.0, 0.0))
    assert exact.t.shape == (501,)
    np.testing.assert_array_equal(exact.pose, np.asarray(short_run.pose)[::4])
    np.testing.assert_array_equal(exact.torque, np.asarray(short_run.torque)[::4])


def test_log_from_trajectory_checks_its_input(short_run):
    with pytest.raises(ValueError, match="whole multiple of the trajectory's step"):
        log_from_trajectory(short_run, rate=300.0)
    with pytest.raises(ValueError, match="whole multiple"):
        log_from_trajectory(short_run, rate=2000.0)  # faster than the simulation
    with pytest.raises(ValueError, match="rate must be"):
        log_from_trajectory(short_run, rate=-1.0)
    with pytest.raises(ValueError, match="noise.torque_step must be"):
        log_from_trajectory(short_run, noise=LogNoise(torque_step=-0.1))
    with pytest.raises(ValueError, match="a log of a diverged run is not a log"):
        log_from_trajectory(short_run._replace(diverged=np.bool_(True)))
    batch = short_run._replace(t=np.stack([short_run.t, short_run.t]))
    with pytest.raises(ValueError, match=r"one rollout .* got trajectory.t of shape \(2, 2001\)"):
        log_from_trajectory(batch)


def synthetic_trajectory(n=200_001, dt=1e-3) -> w.Trajectory:
    """A 200 s Trajectory-shaped record (only the fields a log reads), built directly."""
    t = dt * np.arange(n)
    fields = dict.fromkeys(w.Trajectory._fields)
    fields.update(
        t=t,
        pose=np.stack([0.5 * t, np.sin(0.1 * t), 0.05 * t], axis=1),
        wheel_speed=np.stack([5 + np.sin(t), 4 + np.cos(t)], axis=1),
        torque=np.stack([3 * np.sin(0.3 * t), 2 * np.cos(0.7 * t)], axis=1),
        target=np.zeros((n, 2)),
        diverged=np.bool_(False),
        t_diverged=np.inf,
    )
    return w.Trajectory(**fields)


def test_log_noise_has_the_stated_statistics():
    truth = synthetic_trajectory()
    noise = LogNoise(pose_m=0.02, heading_rad=0.005, wheel_speed_rel=0.01, torque_step=0.05)
    log = log_from_trajectory(truth, rate=100.0, noise=noise, seed=3)
    kept = slice(None, None, 10)
    assert log.t.shape == (20_001,)
    pose_error = log.pose - truth.pose[kept]
    np.testing.assert_allclose(pose_error.std(axis=0), [0.02, 0.02, 0.005], rtol=0.03)
    np.testing.assert_allclose(pose_error.mean(axis=0), 0.0, atol=1e-3)
    relative = log.wheel_speed / truth.wheel_speed[kept] - 1
    np.testing.assert_allclose(relative.std(axis=0), 0.01, rtol=0.03)
    steps = log.torque / 0.05
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)  # multiples of the step
    assert np.abs(log.torque - truth.torque[kept]).max() <= 0.025 + 1e-12
    again = log_from_trajectory(truth, rate=100.0, noise=noise, seed=3)
    np.testing.assert_array_equal(again.pose, log.pose)  # the seed fixes the draw


def test_bags_without_rosbags_name_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rosbags", None)  # import rosbags now fails
    with pytest.raises(ImportError, match=r'pip install "wmrjax\[robot\]"'):
        read_bag(tmp_path / "bag")
    with pytest.raises(ImportError, match=r'pip install "wmrjax\[robot\]"'):
        write_bag(sample_log(n=3), tmp_path / "bag")
