"""The checks of a scenario at the edge, before tracing: bad input raises ValueError naming it."""

import numpy as np

from wmrjax._infra.validation import check_batch_shape, concrete, named_leaves, reject_sequences
from wmrjax.model.scenario import Scenario, paper_scenario

# +inf means "never switched off" and "no torque limit"
_INF_ALLOWED = {"slip.t_off", "robot.torque_limit", "estimate.torque_limit"}
_NONNEGATIVE = {"robot.a", "estimate.a"}  # G may sit on the axle


def check_scenario(scenario: Scenario, batch_ndim: int = 0) -> None:
    """Shapes as in `paper_scenario()`, no NaN, positive robots, no inf but +inf where
    allowed (slip.t_off: never off; the torque limits: none)."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a wmrjax.Scenario, got {type(scenario).__name__}")
    reject_sequences(scenario, "scenario", "write jnp.asarray({value!r})")
    reference = dict(named_leaves(paper_scenario()))
    reference.update(_knot_shapes(scenario.slip, batch_ndim))
    batch_shape = None
    for name, leaf in named_leaves(scenario):
        batch_shape = check_batch_shape(
            name, np.shape(leaf), np.shape(reference[name]), batch_ndim, batch_shape, "scenario"
        )
        value = concrete(leaf)
        if value is None:
            continue
        if np.any(np.isnan(value)):
            raise ValueError(f"scenario.{name} contains NaN")
        if name in _INF_ALLOWED:
            bad_inf = np.isneginf(value)
        else:
            bad_inf = np.isinf(value)
        if np.any(bad_inf):
            raise ValueError(f"scenario.{name} contains inf")
        if name.startswith(("robot.", "estimate.")):
            low_ok = value >= 0 if name in _NONNEGATIVE else value > 0
            if not np.all(low_ok):
                raise ValueError(f"scenario.{name} must be positive, got {value}")
        if name == "slip.knot_step" and not np.all(value > 0):
            raise ValueError(f"scenario.slip.knot_step must be > 0 s, got {value}")
        if name == "slip.ramp" and np.any(value < 0):
            raise ValueError(f"scenario.slip.ramp must be >= 0 s (0: a hard step), got {value}")


def _knot_shapes(slip, batch_ndim: int) -> dict[str, np.ndarray]:
    """Templates of the knot leaves, (K, 3) and (), if the profile has knots; K ≥ 2."""
    if slip.knots is None and slip.knot_step is None:
        return {}
    if slip.knots is None or slip.knot_step is None:
        raise ValueError("scenario.slip needs knots and knot_step together (wmrjax.with_knots)")
    shape = np.shape(slip.knots)[batch_ndim:]
    if len(shape) != 2 or shape[0] < 2 or shape[1] != 3:
        raise ValueError(f"scenario.slip.knots must have shape (K, 3), K >= 2, got {shape}")
    return {"slip.knots": np.zeros(shape), "slip.knot_step": np.zeros(())}
