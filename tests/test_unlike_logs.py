"""experiments.unlike_logs: the family is drawn from its seed, its logs have the stated
properties, each truth is what was simulated, and the table judges what the CLI says."""

import dataclasses
import math

import jax
import numpy as np
import pytest
from helpers import exit_status
from scipy.integrate import solve_ivp

from experiments import numpy_model, unlike_logs
from tuning.cli import EXIT_HELP
from wmrjax import Gains, RobotLog, paper_scenario, plant_derivative, stack_scenarios
from wmrjax.identification.dynamics import DYNAMICS, dynamics_of

SHORT = 3.0  # s, the runs of these tests


def short(index: int, **fields) -> unlike_logs.LogSpec:
    """Dev spec `index`, `SHORT` s long unless t_final is given, with fields replaced."""
    return dataclasses.replace(unlike_logs.draw_spec(1, index), **{"t_final": SHORT, **fields})


def test_the_specs_are_drawn_from_their_seed_within_the_stated_ranges():
    specs = [unlike_logs.draw_spec(7, i) for i in range(60)]
    assert specs[:5] == [unlike_logs.draw_spec(7, i) for i in range(5)]  # deterministic
    assert unlike_logs.draw_spec(1, 0) != unlike_logs.draw_spec(2, 0)
    for s in specs:
        assert 0.7 <= s.scale <= 1.3 and 0 <= s.dropped <= 0.03
        assert all(0.3 <= f <= 1.5 for f in s.slip_freq)
        assert all(0.2 <= f <= 1.2 for f in s.dist_freq)
        assert 50 <= s.rate <= 200 and abs(1000 / s.rate - round(1000 / s.rate)) < 1e-9
        assert 0.01 <= s.pose_noise <= 0.02 and 0.01 <= s.heading_noise <= 0.02
        assert 0.01 <= s.wheel_speed_noise <= 0.02
        assert s.control_rate in (None, 100.0, s.rate)
        assert math.hypot(*s.pose0[:2]) > 0
    assert {s.plant for s in specs} == {"paper", "lagrangian"}
    assert {s.target for s in specs} == {"weave", "eight", "circle"}
    assert any(s.control_rate is None for s in specs) and any(s.control_rate for s in specs)
    assert any(s.clock_offset == 0 for s in specs) and any(s.clock_offset > 0 for s in specs)
    assert unlike_logs.SPLITS == {"dev": 1, "test": 2}


@pytest.fixture(scope="module")
def held():
    """A held-torque log: 200 Hz, a controller at 100 Hz, clock at 1234.5 s, 3 % dropped."""
    spec = short(0, plant="paper", rate=200.0, control_rate=100.0, clock_offset=1234.5)
    spec = dataclasses.replace(spec, dropped=0.03)
    return spec, *unlike_logs.make_log(spec)


def test_a_held_log_has_its_rate_clock_drops_and_piecewise_constant_torques(held):
    spec, log, truth = held
    again, _ = unlike_logs.make_log(spec)
    for a, b in zip(log, again, strict=True):
        np.testing.assert_array_equal(a, b)  # deterministic from the spec
    RobotLog.of(*log)  # passes the log's checks
    samples = round(SHORT * spec.rate) + 1
    assert log.t.shape[0] == samples - round(0.03 * samples)
    assert log.t[0] == 1234.5 and log.sample_step == pytest.approx(1 / spec.rate)
    run_t = log.t - spec.clock_offset
    assert abs(run_t[-1] - SHORT) < 1e-9  # the first and last rows are kept
    tick = np.floor(run_t * spec.control_rate + 1e-9)
    same = tick[1:] == tick[:-1]
    assert same.sum() > 100  # pairs of samples in one update
    changes = np.any(np.diff(log.torque, axis=0) != 0, axis=1)
    assert not changes[same].any()  # held within an update
    assert changes[~same].mean() > 0.9  # and updated at the next


def test_a_held_log_is_the_true_plant_under_its_held_torques(held):
    """Each update of the noise-free log, replayed by scipy's DOP853 through
    `plant_derivative` of the truth from the log's state at its start, ends at the log's
    next update. (Not the one from the slips' onset: RK4 steps the slip's jump with k1
    before it, 1/6 of a step too late, about 3e-4 m.)"""
    spec = dataclasses.replace(
        held[0], pose_noise=0.0, heading_noise=0.0, wheel_speed_noise=0.0, torque_step=0.0
    )
    log, truth = unlike_logs.make_log(dataclasses.replace(spec, dropped=0.0, clock_offset=0.0))
    rates = jax.jit(
        lambda t, y, tau: jax.numpy.concatenate(
            plant_derivative(t, y[:3], y[3:], tau, truth.scenario, truth.plant)
        )
    )
    state = np.concatenate([log.pose, log.wheel_speed], axis=1)
    starts = [i for i in range(0, log.t.shape[0] - 2, 2) if log.t[i] != unlike_logs.SLIP_ON]
    assert len(starts) == round(SHORT * spec.control_rate) - 1
    for i in starts:  # one update per two samples
        ivp = solve_ivp(
            lambda t, y, tau=log.torque[i]: np.asarray(rates(t, y, tau)),
            (log.t[i], log.t[i + 2]),
            state[i],
            method="DOP853",
            rtol=1e-11,
            atol=1e-11,
        )
        np.testing.assert_allclose(ivp.y[:, -1], state[i + 2], rtol=0, atol=1e-9)


def test_a_sampled_log_ends_where_the_numpy_model_takes_its_truth():
    """The independent NumPy simulator, run on the returned truth, ends at the noise-free
    log's last pose: the truth is what was simulated. And its dynamics are the nominal
    robot's times the scale."""
    spec = short(
        1,
        t_final=2.3,  # the slips on for the last 0.3 s
        plant="paper",
        control_rate=None,
        rate=100.0,
        pose_noise=0.0,
        heading_noise=0.0,
        wheel_speed_noise=0.0,
        torque_step=0.0,
        dropped=0.0,
        clock_offset=0.0,
    )
    log, truth = unlike_logs.make_log(spec)
    arrays = numpy_model.scenario_arrays(stack_scenarios([truth.scenario]))
    gains = [np.asarray(g, float) for g in Gains.paper()]
    gains = (*gains[0], *gains[1], *gains[2:])
    final = numpy_model.rollout(arrays, gains, unlike_logs.DT, round(spec.t_final / unlike_logs.DT))
    np.testing.assert_allclose(final[:3, 0], log.pose[-1], atol=1e-8)
    np.testing.assert_allclose(final[3:5, 0], log.wheel_speed[-1], atol=1e-6)
    nominal = np.asarray(dynamics_of(paper_scenario().robot))
    expected = dict(zip(DYNAMICS, spec.scale * nominal, strict=True))
    assert {k: truth.values[k] for k in DYNAMICS} == pytest.approx(expected, rel=1e-12)
    assert truth.plant == "paper"


def identified(dynamics, stderr=None, failed=False) -> dict:
    """An identified.json as the CLI writes it, with what judge reads."""
    return {
        "dynamics": dict(zip(DYNAMICS, dynamics, strict=True)),
        "dynamics_stderr": dict(zip(DYNAMICS, stderr or (None,) * 3, strict=True)),
        "residual_rms_over_noise": {"x": 1.0, "wheel_speed_r": 2.0},
        "verdict": {"failed": failed, "causes": ["a cause"] if failed else []},
    }


def test_judge_and_summary_count_right_failed_and_wrong_robots():
    truth = dict(zip(DYNAMICS, (0.2, -0.05, 0.01), strict=True))
    right = identified((0.204, -0.0499, 0.0102), (0.002, 0.001, 2e-4))
    wrong = identified((0.2, -0.05, 0.02))
    rows = [
        unlike_logs.judge(truth, {"exit": 0, "wall_s": 3.0, "identified": right}),
        unlike_logs.judge(truth, {"exit": 0, "wall_s": 5.0, "identified": wrong}),
        unlike_logs.judge(
            truth, {"exit": 4, "wall_s": 1.0, "identified": {**wrong, "verdict": {"failed": True}}}
        ),
        unlike_logs.judge(truth, {"exit": None, "wall_s": 9.0, "identified": None}),
    ]
    assert [r["outcome"] for r in rows] == ["right", "wrong robot, exit 0", "failed", "other"]
    covered = [q["covered"] for q in rows[0]["quantities"].values()]
    assert covered == [False, True, True]  # 0.004 off with 1.96 × 0.002 = 0.00392
    assert rows[1]["quantities"]["coriolis"]["relative_error"] == pytest.approx(1.0)
    totals = unlike_logs.summary(rows)
    assert totals["right"] == 1 and totals["failed_exit_4"] == 1
    assert totals["wrong_robot_exit_0"] == 1 and totals["other"] == 1
    assert totals["wall_s"] == {"mean": 4.5, "max": 9.0}


def test_main_writes_the_table_of_what_the_cli_said(tmp_path, monkeypatch, capsys):
    spec = short(2, control_rate=None, plant="paper")
    monkeypatch.setattr(unlike_logs, "family", lambda n, seed: [spec] * n)
    said = identified((1.0, 1.0, 1.0))
    monkeypatch.setattr(
        unlike_logs,
        "identify_log",
        lambda csv, out, extra, timeout, code: {"exit": 0, "wall_s": 2.0, "identified": said},
    )
    result = unlike_logs.main(["--count", "1", "--out", str(tmp_path), "--quiet"])
    assert result["summary"]["wrong_robot_exit_0"] == 1
    assert (tmp_path / "logs" / f"{spec.name}.csv").exists()
    table = (tmp_path / "unlike_logs.md").read_text()
    assert f"| {spec.name} |" in table and "wrong robot with exit 0: 1" in table
    assert "wrong robot with exit 0: 1" in capsys.readouterr().out


def test_help_and_a_non_empty_out(tmp_path, capsys):
    assert exit_status(unlike_logs.main, ["--help"]) == 0
    assert capsys.readouterr().out.rstrip().endswith(EXIT_HELP)
    (tmp_path / "notes.txt").write_text("mine\n")
    assert exit_status(unlike_logs.main, ["--out", str(tmp_path)]) == 2
    assert f"--out {tmp_path} is not empty" in capsys.readouterr().err


@pytest.mark.slow
def test_a_short_log_goes_through_the_cli(tmp_path):
    """End to end: a 4 s log, tuning.identify in a subprocess, its row judged."""
    from wmrjax.io.csv_log import write_csv

    spec = dataclasses.replace(unlike_logs.draw_spec(1, 0), t_final=4.0)
    log, truth = unlike_logs.make_log(spec)
    write_csv(log, tmp_path / "log.csv")
    (tmp_path / "run").mkdir()
    run = unlike_logs.identify_log(tmp_path / "log.csv", tmp_path / "run", [], 900.0)
    row = unlike_logs.judge(truth.values, run)
    assert run["exit"] in (0, 4) and run["identified"] is not None
    assert set(row["quantities"]) == set(DYNAMICS)
    assert row["verdict"] in ("passed", "failed")
    assert (row["exit"] == 4) == (row["verdict"] == "failed")
