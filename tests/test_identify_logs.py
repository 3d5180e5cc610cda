"""Logs as robots write them: units checked by the log's own kinematics, dropped rows
bridged, the torque held between samples, noise levels read off the log."""

import jax.numpy as jnp
import numpy as np
import pytest

from wmrjax import Gains, PaperPlant, figure_eight, paper_scenario, simulate
from wmrjax.identification.noise_level import NOISE_FLOOR, chosen_noise, noise_from_log
from wmrjax.identification.replay import replay
from wmrjax.identification.windows import TORQUE_CURVATURE, Windows
from wmrjax.io.csv_log import read_csv, write_csv
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise, log_from_trajectory


def unicycle(rate=100.0, seconds=8.0, r=0.05, b=0.2) -> RobotLog:
    """A noise-free differential-drive run on a figure-eight, its wheel speeds from its path."""
    t = np.arange(0.0, seconds, 1 / rate)
    speed, turn = 0.5 + 0.1 * np.sin(t), 1.2 * np.sin(0.6 * t)
    heading = np.cumsum(turn) / rate
    x, y = np.cumsum(speed * np.cos(heading)) / rate, np.cumsum(speed * np.sin(heading)) / rate
    wheels = np.stack([(speed + b * turn) / r, (speed - b * turn) / r], axis=1)
    return RobotLog.of(t, np.stack([x, y, heading], axis=1), wheels, np.zeros((len(t), 2)))


def in_degrees(log: RobotLog) -> RobotLog:
    return RobotLog(log.t, np.column_stack([log.pose[:, :2], np.degrees(log.pose[:, 2])]), *log[2:])


@pytest.fixture(scope="module")
def run():
    paper = figure_eight(paper_scenario())
    truth = paper._replace(robot=paper.robot.scaled_inertia(1.3))
    return truth, simulate(Gains.paper(), truth, dt=1e-3, t_final=6.0)


def test_a_heading_in_degrees_is_refused_with_what_to_do(tmp_path):
    log = unicycle()
    with pytest.raises(ValueError, match=r"log θ looks like degrees: its heading turns 5\d"):
        in_degrees(log).check()
    write_csv(log, tmp_path / "rad.csv")
    read_csv(tmp_path / "rad.csv")  # radians pass
    pose = np.column_stack([log.pose[:, :2], np.degrees(log.pose[:, 2])])
    degrees = RobotLog(log.t, pose, log.wheel_speed, log.torque)
    lines = ["t,x,y,theta,wheel_speed_r,wheel_speed_l,torque_r,torque_l"]
    rows = np.column_stack([degrees.t, degrees.pose, degrees.wheel_speed, degrees.torque])
    lines += [",".join(repr(v) for v in row) for row in rows.tolist()]
    (tmp_path / "deg.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"deg.csv: log θ looks like degrees.*np.radians"):
        read_csv(tmp_path / "deg.csv")


def test_times_in_milliseconds_are_refused_at_any_rate():
    fast = unicycle(rate=2000.0, seconds=3.0)  # 0.5 ms steps: the median-step rule cannot see ms
    in_ms = fast._replace(t=1000 * fast.t)
    with pytest.raises(ValueError, match=r"log.t looks like milliseconds.*0.05 mm per radian"):
        in_ms.check()
    with pytest.raises(ValueError, match="its median step is 10"):
        unicycle()._replace(t=1000 * unicycle().t).check()


def test_a_turn_in_place_and_our_own_logs_pass(run):
    t = np.arange(0.0, 10.0, 0.01)
    pose = np.column_stack([0.003 * np.sin(t), 0.002 * np.cos(t), 2.0 * t])  # M barely moves
    wheels = np.column_stack([np.full_like(t, 8.0), np.full_like(t, -8.0)])
    RobotLog.of(t, pose, wheels, wheels)
    _, trajectory = run
    for rate in (50.0, 100.0, 200.0):
        for noise in (LogNoise(), LogNoise(0.02, 0.02, 0.02), LogNoise(0.0, 0.0, 0.0, 0.0)):
            log = log_from_trajectory(trajectory, rate=rate, noise=noise, seed=1)  # checked
            with pytest.raises(ValueError, match="looks like degrees"):
                RobotLog.of(*in_degrees(log))  # read as a CSV is: θ unwrapped first


def _dropped(log: RobotLog, share: float, seed: int = 0) -> RobotLog:
    keep = np.random.default_rng(seed).random(len(log.t)) >= share
    keep[[0, -1]] = True
    return RobotLog(*(None if x is None else x[keep] for x in log))


def test_windows_spanning_dropped_rows_are_bridged_not_left_out(run):
    _, trajectory = run
    log = log_from_trajectory(trajectory, seed=0)
    intact = Windows.of(log, 0.5, LogNoise(), TORQUE_CURVATURE)
    dropped = _dropped(log, 0.03)
    gaps = Windows.of(dropped, 0.5, LogNoise(), TORQUE_CURVATURE)
    assert gaps.t.shape == intact.t.shape and gaps.left_out == intact.left_out  # none lost
    missing = ~np.isin(np.round(intact.t, 6), np.round(dropped.t - dropped.t[0], 6))
    starts = missing & ~np.concatenate([np.zeros((len(missing), 1), bool), missing[:, :-1]], 1)
    assert gaps.gaps_bridged == starts.sum() > 10  # every run of dropped rows in a window
    np.testing.assert_array_equal(~gaps.observed, missing)
    assert gaps.samples_used + gaps.samples_left_out == len(dropped.t)
    assert gaps.samples_used == gaps.observed.sum() == intact.samples_used - (~gaps.observed).sum()
    np.testing.assert_allclose(gaps.t, intact.t, atol=1e-9)  # the same nodes, 10 ms apart
    assert np.all(np.isinf(gaps.sigma[missing])) and np.all(np.isfinite(gaps.sigma[~missing]))
    # the replay over a bridged window is the intact one's at the logged samples
    k = int(np.argmax((~gaps.observed).sum(axis=1)))
    truth, _ = run
    args = (truth, PaperPlant(), jnp.asarray(intact.measured[k, 0]))
    full = replay(*args, jnp.asarray(intact.t[k]), jnp.asarray(intact.torque[k]), 2)
    bridged = replay(*args, jnp.asarray(gaps.t[k]), jnp.asarray(gaps.torque[k]), 2)
    seen = gaps.observed[k]
    assert 0 < np.abs(np.asarray(bridged - full))[seen].max() < 0.2 * 0.01  # < 0.2 noise levels


def test_a_held_torque_that_is_not_smooth_splits_the_window_at_a_gap(run):
    _, trajectory = run
    log = _dropped(log_from_trajectory(trajectory, seed=0), 0.03)
    chatter = np.where(np.arange(len(log.t))[:, None] % 2 == 0, 50.0, -50.0) * np.ones(2)
    gaps = int(np.sum(np.diff(log.t) > 0.015))
    held = Windows.of(log._replace(torque=chatter), 0.5, LogNoise(), TORQUE_CURVATURE, "zoh")
    assert held.gaps_bridged == 0 and held.gaps_split == gaps and held.left_out == 0
    assert held.t.shape[0] > 12  # more than the 6 s log's 12 whole windows
    assert held.samples_used + held.samples_left_out == len(log.t)
    assert held.samples_used > 0.8 * len(log.t)  # pieces shorter than 1/4 window left out
    padded = ~held.observed & (np.diff(held.t, axis=1, prepend=-1.0) == 0)
    assert padded.sum() == (~held.observed).sum() > 0  # not logged: only the padding
    assert np.all(np.diff(held.t, axis=1) <= 0.0100001)  # no window spans a gap
    smooth = Windows.of(log, 0.5, LogNoise(), TORQUE_CURVATURE, "zoh")
    assert smooth.gaps_split <= 2 and smooth.gaps_bridged > 10  # split in the transient only


def _held_run():
    """A run under a torque that a 100 Hz controller holds: logged at its updates, and its
    truth from a replay on a 0.1 ms grid (the held torque exact there)."""
    scenario = figure_eight(paper_scenario())
    t = 0.01 * np.arange(51)
    rng = np.random.default_rng(0)
    torque = np.cumsum(rng.normal(0.0, 0.5, (51, 2)), axis=0) + [2.0, 1.0]
    fine_t = np.linspace(0.0, 0.5, 5001)
    fine_torque = torque[np.minimum((fine_t / 0.01 + 1e-9).astype(int), 50)]
    start = jnp.array([0.0, 0.0, 0.1, 5.0, 5.0])
    fine = replay(scenario, PaperPlant(), start, jnp.asarray(fine_t), jnp.asarray(fine_torque), 1)
    return scenario, start, t, torque, np.asarray(fine)[::100]


def test_a_held_torque_is_replayed_better_as_held():
    scenario, start, t, torque, truth = _held_run()
    errors = {
        hold: np.abs(
            np.asarray(replay(scenario, PaperPlant(), start, t, jnp.asarray(torque), 2, hold))
            - truth
        ).max()
        for hold in ("zoh", "linear")
    }
    assert errors["zoh"] < 0.05 * errors["linear"], errors  # 0.01 × measured (1 s)
    with pytest.raises(ValueError, match="hold must be one of"):
        replay(scenario, PaperPlant(), start, t, jnp.asarray(torque), 2, "cubic")


def test_a_held_torque_keeps_every_window(run):
    _, trajectory = run
    log = log_from_trajectory(trajectory, seed=0)
    linear = Windows.of(log, 0.5, LogNoise(), TORQUE_CURVATURE, "linear")
    held = Windows.of(log, 0.5, LogNoise(), TORQUE_CURVATURE, "zoh")
    assert linear.left_out >= 1 and held.left_out == 0 and held.hold == "zoh"
    with pytest.raises(ValueError, match="hold must be one of"):
        Windows.of(log, 0.5, LogNoise(), hold="cubic")


@pytest.mark.parametrize("rate", [50.0, 100.0, 200.0])
def test_noise_levels_are_read_off_the_log(run, rate):
    _, trajectory = run
    for truth in (
        LogNoise(0.01, 0.01, 0.01),
        LogNoise(0.02, 0.02, 0.02),
        LogNoise(0.02, 0.01, 0.01),
    ):
        found = noise_from_log(log_from_trajectory(trajectory, rate=rate, noise=truth, seed=2))
        np.testing.assert_allclose(found[:3], truth[:3], rtol=0.15, err_msg=str(rate))
    exact = log_from_trajectory(trajectory, rate=rate, noise=LogNoise(0.0, 0.0, 0.0, 0.0))
    raw = noise_from_log(exact, floor=LogNoise(0.0, 0.0, 0.0, 0.0))
    assert all(0 <= a < 0.5 * b for a, b in zip(raw[:3], NOISE_FLOOR[:3], strict=True))
    assert noise_from_log(exact) == NOISE_FLOOR  # floored: the residuals have a level
    Windows.of(exact, 0.5, noise_from_log(exact))  # no division by 0


def test_given_levels_are_used_and_the_others_read_off_the_log(run):
    _, trajectory = run
    log = log_from_trajectory(trajectory, seed=0)
    used, record = chosen_noise(log, pose_m=0.05, heading_rad=None, wheel_speed_rel=None)
    assert used.pose_m == 0.05 and used.heading_rad == pytest.approx(0.01, rel=0.15)
    assert record["source"] == {"pose_m": "flags", "heading_rad": "log", "wheel_speed_rel": "log"}
    assert record["from_log"]["pose_m"] == pytest.approx(0.01, rel=0.15)
    short = RobotLog(*(None if x is None else x[:12] for x in log))
    with pytest.raises(ValueError, match="too few to read its noise levels"):
        chosen_noise(short, pose_m=0.01)
    used, record = chosen_noise(short, pose_m=0.01, heading_rad=0.01, wheel_speed_rel=0.01)
    assert record["from_log"] is None and set(record["source"].values()) == {"flags"}


@pytest.mark.slow
def test_the_command_line_reports_the_noise_levels_and_the_hold(run, tmp_path, capsys):
    from helpers import read_json

    from tuning.identify import main as identify_main

    _, trajectory = run
    write_csv(_dropped(log_from_trajectory(trajectory, seed=0), 0.03), tmp_path / "run.csv")
    argv = [str(tmp_path / "run.csv"), "--no-plots", "--quiet", "--max-evaluations", "1"]
    identify_main([*argv, "--out", str(tmp_path / "log")])
    said = capsys.readouterr().out
    assert "read off the log: pose_m 0.0" in said and "gaps bridged" in said
    found = read_json(tmp_path / "log" / "identified.json")
    assert set(found["noise"]["source"].values()) == {"log"}
    assert found["noise"]["used"] == found["noise"]["from_log"] == found["noise_used"]
    assert found["noise"]["used"]["pose_m"] == pytest.approx(0.01, rel=0.15)
    assert found["gaps_bridged"] > 5 and found["torque_hold"] == "linear"
    identify_main([*argv, "--out", str(tmp_path / "flags"), "--pose-noise", "0.03"])
    identify_main([*argv, "--out", str(tmp_path / "zoh"), "--torque-hold", "zoh"])
    flags = read_json(tmp_path / "flags" / "identified.json")["noise"]
    assert flags["used"]["pose_m"] == 0.03 and flags["source"]["pose_m"] == "flags"
    assert flags["from_log"] == found["noise"]["from_log"]
    held = read_json(tmp_path / "zoh" / "identified.json")
    assert held["torque_hold"] == "zoh" and held["windows_left_out"] == 0
