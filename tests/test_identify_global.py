"""The global fit: frequencies that are not the paper's found by the search, one compiled
program for every start, and the verdict's checks for a log that does not pin the robot."""

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from wmrjax import Gains, PaperPlant, figure_eight, paper_scenario, simulate
from wmrjax.identification.dynamics import dynamics_of
from wmrjax.identification.identify import held_out_windows, identify
from wmrjax.identification.leaves import guess_scenario, space_of
from wmrjax.identification.prediction import Prediction
from wmrjax.identification.result import LocalSolve
from wmrjax.identification.search import Search, equation_data, natural_frequencies
from wmrjax.identification.verdict import verdict
from wmrjax.identification.windows import speed_floor
from wmrjax.io.simulated_log import LogNoise, log_from_trajectory

SLIP_FREQ = (0.7, 1.3, 0.9)  # rad/s: not the paper's (1, 0.5, 0)
DISTURBANCE_FREQ = (0.8, 0.3)  # rad/s: not the paper's (0.5, 0.4)


def _unlike(t_final: float):
    """A heavier robot under slips and a disturbance at frequencies not the paper's."""
    paper = figure_eight(paper_scenario())
    return paper._replace(
        robot=paper.robot.scaled_inertia(1.2),
        slip=paper.slip._replace(
            amp=jnp.array([1.5, 1.0, 0.4]),
            bias=jnp.array([0.1, -0.1, 0.3]),
            freq=jnp.array(SLIP_FREQ),
            phase=jnp.array([0.3, 1.2, -0.5]),
        ),
        disturbance=paper.disturbance._replace(
            freq=jnp.array(DISTURBANCE_FREQ), phase=jnp.array([0.4, 1.0])
        ),
    )


def _log(truth, t_final):
    return log_from_trajectory(simulate(Gains.paper(), truth, dt=1e-3, t_final=t_final), seed=0)


def _slips_searched(truth):
    """(space, the search's best start) on an 8 s log of truth's slips alone (the robot
    known, no disturbance): a small space, a quick compile."""
    log = _log(truth._replace(disturbance=guess_scenario().disturbance), 8.0)
    base = figure_eight(guess_scenario())._replace(robot=truth.robot)
    space = space_of(("slip.amp", "slip.bias", "slip.freq", "slip.phase"), base)
    data = equation_data(log, LogNoise(), 1.0, speed_floor(log))
    return space, Search(space, PaperPlant()).starts(data, 1)[0]


def test_the_search_finds_slip_frequencies_that_are_not_the_papers():
    space, best = _slips_searched(_unlike(8.0))
    found = natural_frequencies(space, best.theta)
    # γ̇_R, γ̇_L to a few hundredths of a rad/s over 6 s of slip
    np.testing.assert_allclose([found["slip.freq1"], found["slip.freq2"]], SLIP_FREQ[:2], atol=0.05)


def test_the_search_takes_out_a_sinusoid_that_the_log_does_not_hold():
    # η̇ constant (its slip frequency 0), γ̇_R, γ̇_L at 1 and 0.5 rad/s
    space, best = _slips_searched(paper_scenario())
    assert best.label.endswith("without slip.amp3"), best.label
    amp = dict(zip(space.names(), np.asarray(best.theta), strict=True))
    assert amp["slip.amp3"] < 1e-12  # zero (the polar form's guard): its freq and phase held
    np.testing.assert_allclose([amp["slip.amp1"], amp["slip.amp2"]], [2.0, 1.5], rtol=0.05)
    found = natural_frequencies(space, best.theta)
    np.testing.assert_allclose([found["slip.freq1"], found["slip.freq2"]], [1.0, 0.5], atol=0.05)


@pytest.mark.slow
def test_a_log_at_other_frequencies_is_never_a_wrong_robot_that_passes():
    # the search does not yet find this log's robot (docs/identification.md): what must
    # hold is the verdict, a robot off by more than 5 % fails
    truth = _unlike(20.0)
    fit = identify(_log(truth, 20.0), figure_eight(guess_scenario()), search=True)
    true_dynamics = np.asarray(dynamics_of(truth.robot))
    right = np.all(np.abs(fit.dynamics / true_dynamics - 1) < 0.05)
    assert right or verdict(fit).failed, (fit.dynamics, true_dynamics, verdict(fit))
    assert "frequencies found" in fit.slip_model
    assert len(fit.starts) == 2 and fit.held_out_rms_sigma is not None


def test_every_start_and_stage_runs_one_compiled_program(monkeypatch):
    """The local solves from every start, the held-out windows and the last solve all
    evaluate the residuals' and the Jacobian's programs compiled once."""
    import jax

    compiled = []
    jit = jax.jit

    def counting(fun, *args, **kwargs):
        wrapped = jit(fun, *args, **kwargs)
        compiled.append(wrapped)
        return wrapped

    truth = figure_eight(guess_scenario())
    log = _log(truth, 5.0)
    monkeypatch.setattr("wmrjax.identification.identify.jax.jit", counting)
    fit = identify(
        log, truth, ("robot.m_g", "disturbance.bias"), search=False, starts=2, hold_out=3
    )
    monkeypatch.undo()
    assert len(fit.starts) == 2 and fit.held_out_rms_sigma is not None
    sizes = [f._cache_size() for f in compiled]
    assert len(compiled) == 2 and sizes == [1, 1], sizes  # residuals, Jacobian: once each


def test_held_out_windows_are_every_kth():
    assert np.flatnonzero(held_out_windows(12, 5)).tolist() == [2, 7]
    assert not held_out_windows(9, 5).any() and not held_out_windows(12, 0).any()


def _judged(**changes):
    """The verdict of a fit that explains its log, with `changes`."""
    fit = dict(
        names=("robot.m_g",),
        estimate=np.array([13.0]),
        identifiable=np.array([True]),
        at_bound=np.array([False]),
        residual_rms_sigma=np.ones(5),
        base_residual_rms_sigma=np.full(5, 20.0),
        prediction=Prediction(2.0, 1.5, 0.03),
        converged=True,
        evaluations=8,
        dynamics=np.array([0.2, -0.06, 0.013]),
        dynamics_stderr=np.array([0.001, 0.001, 0.0002]),
        degrees_of_freedom=10_000,
        starts=(
            LocalSolve("search", 5000.0, np.array([0.2, -0.06, 0.013]), {}),
            LocalSolve("doubled", 5001.0, np.array([0.2, -0.06, 0.013]), {}),
        ),
        held_out_rms_sigma=np.ones(5),
        fitted_rms_sigma=np.ones(5),
    )
    return verdict(SimpleNamespace(**(fit | changes)))


def test_two_equally_good_starts_with_other_dynamics_fail_the_fit():
    assert not _judged().failed
    other = np.array([0.2, -0.06, 0.02])  # B's coefficient 54 % off, the same cost
    starts = (
        LocalSolve("search", 5000.0, np.array([0.2, -0.06, 0.013]), {}),
        LocalSolve("doubled", 5001.0, other, {}),
    )
    result = _judged(starts=starts)
    assert result.failed and "does not determine the robot" in result.causes[0], result
    assert "coriolis" in result.causes[0] and "excites the robot more" in result.advice
    # a start that stopped in a worse minimum is no ambiguity: the best is taken
    worse = (starts[0], starts[1]._replace(cost=6000.0))
    assert not _judged(starts=worse).failed


def test_held_out_windows_far_above_the_fitted_fail_as_overfit():
    result = _judged(held_out_rms_sigma=np.array([1.0, 1.0, 2.0, 1.0, 1.0]))
    assert result.failed and "overfit" in result.causes[0] and "--knots" in result.advice
    assert not _judged(held_out_rms_sigma=np.full(5, 1.2)).failed


def test_dynamics_the_log_pins_only_loosely_fail():
    result = _judged(dynamics_stderr=np.array([0.001, 0.001, 0.0016]))  # 12 % of 0.013
    assert result.failed and "coriolis 12.3 %" in result.causes[0], result


@pytest.mark.slow
def test_a_log_that_does_not_excite_the_robot_fails():
    """At constant speed on a straight line, with no slips, the wheels hardly
    accelerate: the log does not pin the masses, and the verdict says so (here the
    masses run to their box from both starts, with loose standard errors)."""
    steady = guess_scenario()._replace(target=paper_scenario().target)
    log = _log(steady, 8.0)
    late = log.t >= 4.0  # after the start's transient
    log = type(log)(*(None if x is None else x[late] for x in log))
    fit = identify(log, steady, ("robot.m_g", "robot.i_g", "robot.i_w"), search=False)
    result = verdict(fit)
    kinds = ("does not determine the robot", "on the box", "does not pin the robot")
    assert result.failed and all(any(k in c for k in kinds) for c in result.causes), result
