"""Open-loop predictions over a log: how far a scenario's replay drifts from the logged
positions over a horizon."""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from wmrjax.identification.replay import replay
from wmrjax.identification.windows import DEFAULT_HOLD, TORQUE_CURVATURE, Windows
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise
from wmrjax.model.plants import PaperPlant, Plant
from wmrjax.model.scenario import Scenario

PREDICTION_HORIZON = 2.0  # s, of the open-loop predictions that the verdict compares


class Prediction(NamedTuple):
    """Open-loop predictions over the log (`prediction_error`).

    Attributes:
        horizon_s: s, each prediction's length.
        base_m: m, the RMS position error of the base scenario's.
        identified_m: m, the same of the identified scenario's.
    """

    horizon_s: float
    base_m: float
    identified_m: float


def prediction_error(
    scenario: Scenario,
    log: RobotLog,
    *,
    plant: Plant = PaperPlant(),
    horizon: float = PREDICTION_HORIZON,
    substeps: int = 2,
    torque_curvature: float = TORQUE_CURVATURE,
    hold: str = DEFAULT_HOLD,
) -> float:
    """m, RMS position error of open-loop predictions over `horizon` s at the logged
    samples: the log cut into whole segments of that length (with `hold` "linear",
    those whose torque the samples resolve, as in `Windows`), each replayed from its
    first state under the logged torques, held as `hold` says. ValueError where the log holds
    no such segment."""
    segments = Windows.of(log, horizon, LogNoise(), torque_curvature, hold, shortest=1.0)
    return _position_error(scenario, segments, plant, substeps)


def _position_error(scenario: Scenario, segments: Windows, plant: Plant, substeps: int) -> float:
    states = np.asarray(
        _predict(
            scenario,
            jnp.asarray(segments.measured[:, 0]),
            jnp.asarray(segments.t),
            jnp.asarray(segments.torque),
            plant=plant,
            substeps=substeps,
            hold=segments.hold,
        )
    )
    error = (states[..., :2] - segments.measured[..., :2])[segments.observed]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=-1))))


@functools.partial(jax.jit, static_argnames=("plant", "substeps", "hold"))
def _predict(scenario, state0, t, torque, *, plant, substeps, hold):
    """`replay` of each segment (vmapped), one program for every scenario."""
    one = functools.partial(replay, scenario, plant, substeps=substeps, hold=hold)
    return jax.vmap(one)(state0, t, torque)


def predictions(
    base: Scenario,
    found: Scenario,
    log: RobotLog,
    plant: Plant,
    substeps: int,
    torque_curvature: float,
    hold: str = DEFAULT_HOLD,
) -> Prediction | None:
    """The `PREDICTION_HORIZON` s predictions over `log` of `base` and of `found` (the
    identified scenario), as `prediction_error` makes them; None where the log holds no
    such segment whose torques it resolves."""
    try:
        segments = Windows.of(
            log, PREDICTION_HORIZON, LogNoise(), torque_curvature, hold, shortest=1.0
        )
    except ValueError:  # the log is shorter, or no segment's torques are resolved
        return None
    return Prediction(
        PREDICTION_HORIZON,
        _position_error(base, segments, plant, substeps),
        _position_error(found, segments, plant, substeps),
    )
