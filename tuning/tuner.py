"""What every tuning method provides to the shared harness."""

from collections.abc import Callable
from typing import Any, NamedTuple


class StepInfo(NamedTuple):
    """One iteration (gradient) or generation (CMA-ES) of a method."""

    loss: float  # training loss of the current parameters (gradient) or best candidate (CMA-ES)
    grad_norm: float  # global gradient norm; NaN for CMA-ES
    skipped: int  # updates skipped so far because the gradient was not finite
    diverged: int  # training scenarios that diverged in this iteration
    rollouts: int  # scenario-rollouts spent in this iteration


class Method(NamedTuple):
    """A tuner as pure-ish callbacks; `state` must be picklable for checkpoints."""

    name: str
    init: Callable[[Any], Any]  # theta0 (the parameter space's size,) -> state
    step: Callable[[Any, Any], tuple[Any, StepInfo]]  # (state, scenarios) -> (state, info)
    params: Callable[[Any], Any]  # state -> current theta
