"""What an identification fits: the leaves of a scenario, the box each may move in, and
the base scenario before identification.

The plant's dynamics tell apart m_G, I_G + 2 I_D and m_W r² + I_W
(`wmrjax.identification.dynamics`): `ROBOT_LEAVES` fits m_G, I_G and I_W and holds I_D
and m_W at the base scenario's, whose shares of the two sums go to I_G and I_W.
"""

import math

import jax.numpy as jnp

from wmrjax.io.robot_log import RobotLog
from wmrjax.model.robot import RobotParams
from wmrjax.model.scenario import Scenario, paper_scenario, with_knots
from wmrjax.params.space import Positive, Real
from wmrjax.search.scenario_space import ScenarioSpace

ROBOT_LEAVES = ("robot.m_g", "robot.i_g", "robot.i_w")  # what the dynamics can tell apart
SLIP_LEAVES = ("slip.amp", "slip.bias")  # linear in the slips at known frequencies
DISTURBANCE_LEAVES = ("disturbance.bias", "disturbance.amp")
# the sinusoids' frequencies and phases: found by the global search (`search`)
FREQUENCY_LEAVES = ("slip.freq", "slip.phase", "disturbance.freq", "disturbance.phase")
DEFAULT_LEAVES = ROBOT_LEAVES + SLIP_LEAVES + DISTURBANCE_LEAVES  # the base's frequencies
SEARCH_LEAVES = DEFAULT_LEAVES + FREQUENCY_LEAVES  # the default with the global search
KNOT_LEAVES = ROBOT_LEAVES + ("slip.knots",) + DISTURBANCE_LEAVES  # for a `knotted` base


def _without_slip_sinusoids(scenario: Scenario) -> Scenario:
    zero = jnp.zeros(3)
    return scenario._replace(slip=scenario.slip._replace(amp=zero, bias=zero))


def guess_scenario() -> Scenario:
    """The model before identification: the paper's robot, target, slip frequencies and
    onset, with no slip or disturbance known (their amplitudes and biases 0)."""
    paper = _without_slip_sinusoids(paper_scenario())
    zero = jnp.zeros(2)
    return paper._replace(disturbance=paper.disturbance._replace(amp=zero, bias=zero))


def knotted(base: Scenario, log: RobotLog, count: int, step: float | None) -> Scenario:
    """base with its sinusoidal slips off and `count` knots (0) over the log instead
    (`step` s apart; None: spread over the log)."""
    duration = float(log.t[-1] - log.t[0])
    step = duration / (count - 1) if step is None else step
    return with_knots(_without_slip_sinusoids(base), count, step)


def default_domain(leaf: str, base: Scenario):
    """The box an identified leaf may move in: a robot's masses and inertias 1/100 to
    100 times the base's; slips ±10 m/s; disturbance ±100 N·m; frequencies 0–10 rad/s;
    phases ±2π rad; the slip onset anywhere in 0–100 s."""
    part, _, field = leaf.partition(".")
    if part in ("robot", "estimate") and field in RobotParams._fields:
        value = float(getattr(getattr(base, part), field))
        return Positive(value / 100, value * 100)
    boxes = {
        "slip.amp": Real(-10.0, 10.0),
        "slip.bias": Real(-10.0, 10.0),
        "slip.knots": Real(-10.0, 10.0),
        "slip.freq": Real(0.0, 10.0),
        "slip.phase": Real(-2 * math.pi, 2 * math.pi),
        "slip.t_on": Real(0.0, 100.0),
        "disturbance.bias": Real(-100.0, 100.0),
        "disturbance.amp": Real(-100.0, 100.0),
        "disturbance.freq": Real(0.0, 10.0),
        "disturbance.phase": Real(-2 * math.pi, 2 * math.pi),
    }
    if leaf not in boxes:
        raise ValueError(
            f"no default box for {leaf!r}; pass a wmrjax.ScenarioSpace, or one of "
            f"robot.<field>, estimate.<field>, {sorted(boxes)}"
        )
    return boxes[leaf]


def space_of(leaves, base: Scenario) -> ScenarioSpace:
    """The `ScenarioSpace` that `leaves` name over `base`: leaves itself if it is one, else
    a space over the leaf paths with the boxes of `default_domain`."""
    if isinstance(leaves, ScenarioSpace):
        return leaves
    return ScenarioSpace(base, {leaf: default_domain(leaf, base) for leaf in leaves})


def slip_model(space: ScenarioSpace, theta) -> str:
    """What `space` fits the slips as at θ, in words: knots (how many) or sinusoids (with
    the frequencies found, or held at the base's)."""
    names = space.names()
    values = space.to_params(theta)
    if "slip.knots" in space.leaf_names:
        return f"{values['slip.knots'].shape[0]} knots"
    if "slip.freq" in space.leaf_names:
        found = ", ".join(f"{float(f):.3g}" for f in values["slip.freq"])
        return f"sinusoids, frequencies found: {found} rad/s"
    if any(n.startswith("slip.") for n in names):
        held = ", ".join(f"{float(f):.3g}" for f in space.template.slip.freq)
        return f"sinusoids, frequencies held at the base's: {held} rad/s"
    return "not fitted (the base's)"
