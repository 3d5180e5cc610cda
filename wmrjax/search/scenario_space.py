"""Bounded scenario spaces: which leaves of a scenario may move, and within what box.

A `ScenarioSpace` names leaves of a template `Scenario` by path ("slip.amp",
"disturbance.bias", "estimate.m_g", "slip.knots", ...) with a `Positive` or `Real`
domain each, and is a `ParamSpace` over those leaves (a subclass): the same
coordinates θ, box, projection, columns and files as the tuner's gains. An
adversary searches θ; `scenario(theta, base)` puts the moved leaves into a
scenario (any scenario of the template's structure, so a batch is a vmap over
(θ, base)).

`wmrjax.registry.SPACES` names the spaces below for `python -m experiments.worst_case --space`.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax.model.robot import INERTIAL_FIELDS, RobotParams
from wmrjax.model.scenario import Scenario, float_array, paper_scenario, with_knots
from wmrjax.params.space import ParamSpace, Positive, Real, path_name


def _leaves_by_path(scenario: Scenario) -> dict[str, Array]:
    flat = jax.tree_util.tree_flatten_with_path(scenario)[0]
    return {path_name(path): leaf for path, leaf in flat}


class ScenarioSpace(ParamSpace):
    """The leaves of `template` named in `domains`, free within their boxes.

    template: a single `Scenario` (no batch axis), the space's default point;
    domains: {leaf path: `Positive` or `Real`}, bounds in the leaf's units,
    applying to each entry of an array leaf. Every box must be finite, so that
    it can be sampled uniformly.

    It is a `ParamSpace` whose parameters are {leaf path: value} of the free leaves
    (its `default`: the template's, clipped into the box): its names, coordinates,
    box, projection, columns and JSON files are those of every `ParamSpace`.
    """

    def __init__(self, template: Scenario, domains: dict):
        leaves = _leaves_by_path(template)
        unknown = sorted(set(domains) - set(leaves))
        if unknown:
            hint = (
                " (add knots with wmrjax.with_knots)" if any("knot" in u for u in unknown) else ""
            )
            raise ValueError(
                f"no scenario leaves {unknown}{hint}; the template's leaves are {sorted(leaves)}"
            )
        default = {name: jnp.clip(leaves[name], d.low, d.high) for name, d in domains.items()}
        super().__init__(default, dict(domains))
        self.template = template
        low, high = self.box()
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(
                f"every box must be finite in the search coordinates (a Positive needs low > 0), "
                f"got {domains}"
            )

    @property
    def params(self) -> ParamSpace:
        """The space itself, as a `ParamSpace` (what `space.params` gave before the two
        were one)."""
        return self

    def origin(self) -> Array:
        """θ of the template (its leaves clipped into the box)."""
        return self.to_vector(self.default)

    def scenario(self, theta: Array, base: Scenario | None = None) -> Scenario:
        """base (default: the template) with the free leaves set from θ (size,)."""
        values = self.to_params(theta)
        base = self.template if base is None else base
        flat, treedef = jax.tree_util.tree_flatten_with_path(base)
        if treedef != jax.tree.structure(self.template):
            raise ValueError(
                "base must have the template's structure (e.g. knots, if the template has them)"
            )
        leaves = [values.get(path_name(path), leaf) for path, leaf in flat]
        return treedef.unflatten(leaves)

    def coordinates(self, scenario: Scenario) -> Array:
        """θ of a scenario's free leaves, clipped into the box."""
        leaves = _leaves_by_path(scenario)
        free = {name: leaves[name] for name in self.leaf_names}
        return self.project(self.to_vector(free))

    def sample(self, key: Array, n: int) -> Array:
        """n points θ (n, size) drawn uniformly in the box (in θ: log-uniform for `Positive`)."""
        low, high = (jnp.broadcast_to(b, (n, self.size)) for b in self.box())
        return jax.random.uniform(key, (n, self.size), minval=low, maxval=high)


# the slips as sinusoids of bounded size: each channel's amplitude, frequency, phase, bias
SLIP_BOX = {
    "slip.amp": Real(-2.0, 2.0),  # m/s
    "slip.freq": Real(0.2, 2.0),  # rad/s
    "slip.phase": Real(-math.pi, math.pi),  # rad
    "slip.bias": Real(-0.5, 0.5),  # m/s
}


def paper_box() -> ScenarioSpace:
    """The paper's scenario with its slips free as sinusoids (`SLIP_BOX`): every channel's
    amplitude |amp| ≤ 2 m/s, frequency 0.2–2 rad/s, phase in [-π, π], bias |bias| ≤
    0.5 m/s (12 entries; the paper's own slips are inside, η̇'s frequency 0 moved to 0.2,
    which its amplitude 0 makes the same slip). On at 2 s, never off."""
    return ScenarioSpace(paper_scenario(), SLIP_BOX)


def knot_box(count: int = 13, step: float = 1.0, bound: float = 2.0) -> ScenarioSpace:
    """The paper's scenario with its sinusoidal slips replaced by `count` knots every
    `step` s per channel (default 13 over 12 s, 39 entries), each |value| ≤ bound m/s;
    the template has no slip (all knots 0), so a threshold relative to it is one
    relative to a slip-free run."""
    paper = paper_scenario()
    zero = jnp.zeros_like(paper.slip.bias)
    quiet = paper._replace(slip=paper.slip._replace(bias=zero, amp=zero))
    return ScenarioSpace(with_knots(quiet, count, step), {"slip.knots": Real(-bound, bound)})


PATCH_RAMP = 0.2  # s, each edge of a slip patch (smooth, so that the ascent moves the window)


def patch_box(bound: float = 2.0) -> ScenarioSpace:
    """The paper's scenario with its slips replaced by one patch: a constant slip on every
    channel, |value| ≤ bound m/s, switched on at 2–9 s and off at 3–11 s (a window that
    ends before it starts is no slip), each edge a `PATCH_RAMP` smoothstep (5 entries);
    the template has no slip (each value 0)."""
    paper = paper_scenario()
    zero = jnp.zeros_like(paper.slip.bias)
    window = {"ramp": float_array(PATCH_RAMP), "t_off": float_array(10.0)}
    quiet = paper._replace(slip=paper.slip._replace(bias=zero, amp=zero, **window))
    domains = {
        "slip.bias": Real(-bound, bound),  # m/s
        "slip.t_on": Real(2.0, 9.0),  # s
        "slip.t_off": Real(3.0, 11.0),  # s
    }
    return ScenarioSpace(quiet, domains)


def broad() -> ScenarioSpace:
    """`paper_box` plus the slip window (onset 0–6 s, edge 0–0.5 s), the disturbance
    (bias 0–5 N·m, amplitude 0–2 N·m per wheel), the initial pose (each of x, y in m
    and θ in rad within ±0.5) and the controller's model (each inertial parameter
    50–120 % of the true robot's)."""
    robot = RobotParams()
    model = {
        f"estimate.{name}": Positive(0.5 * getattr(robot, name), 1.2 * getattr(robot, name))
        for name in INERTIAL_FIELDS
    }
    return ScenarioSpace(
        paper_scenario(),
        {
            **SLIP_BOX,
            "slip.t_on": Real(0.0, 6.0),
            "slip.ramp": Real(0.0, 0.5),
            "disturbance.bias": Real(0.0, 5.0),
            "disturbance.amp": Real(0.0, 2.0),
            "pose0": Real(-0.5, 0.5),
            **model,
        },
    )
