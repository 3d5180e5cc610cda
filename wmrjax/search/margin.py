"""Robustness margins: the largest slip within which an attack breaks no rollout.

A `SlipFamily` is a `ScenarioSpace` at a reference slip size plus the leaves that
scale with the slip magnitude ρ (m/s): at ρ, a point θ of the space is the scenario
whose scaled leaves are θ's values × ρ / reference, so that the family's box grows
with ρ and the same θ is the same slip shape, larger or smaller (`FAMILIES`: slips as
sinusoids, knot profiles and patches). `margin` finds the largest ρ at which a
worst-case search of a fixed budget (`probe`: uniform draws, then projected gradient
ascent from the worst of them, all at one seed) finds no divergence, by bisection on
ρ between 0 and `rho_max`. It is an upper bound on the true margin, as good as its
attack: a stronger search can only lower it, and the bisection takes "diverges" to
grow with ρ (the box at ρ holds every box below it). Every ρ is searched from the
same draws, and ρ is an argument of the compiled rollouts: one compile serves the
whole bisection.
"""

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array

from wmrjax._infra.devices import map_chunks
from wmrjax._infra.numerics import finite_or_none
from wmrjax.params.space import Real
from wmrjax.search.scenario_space import ScenarioSpace, knot_box, paper_box, patch_box
from wmrjax.search.worst_case import Attack, ascent_start, scored, surrogate_step

CHUNK = 256  # uniform draws evaluated per call
# rollouts that a restart's value-and-gradient counts as: fixed, not measured, so that a
# seed's search is the same everywhere (it took the time of 3.9-7.8 rollouts here)
ASCENT_COST = 4.0


class SlipFamily(NamedTuple):
    """Slips of one shape whose size ρ (m/s) is one number.

    Attributes:
        name: what reports call it.
        space: the family at ρ = `reference` (its box, its sampler).
        scaled: the space's leaves whose values scale with ρ (each a `Real`).
        reference: m/s, the ρ of `space`'s own box.
    """

    name: str
    space: ScenarioSpace
    scaled: tuple[str, ...]
    reference: float

    def factors(self, rho: Array) -> Array:
        """(size,) the factor on each entry of θ at ρ: ρ / reference on the scaled
        leaves, 1 elsewhere."""
        spans = [int(np.prod(shape)) for shape in self.space.shapes]
        mask = np.repeat([name in self.scaled for name in self.space.leaf_names], spans)
        return jnp.where(mask, rho / self.reference, 1.0)

    def scenario(self, theta: Array, rho: Array, base=None):
        """The scenario of θ (size,) at slip magnitude ρ (m/s): base (default: the
        space's template) with the free leaves set (`ScenarioSpace.scenario`)."""
        return self.space.scenario(theta * self.factors(rho), base)

    def sample(self, key: Array, n: int, rho: float, base=None):
        """A batch of n scenarios drawn uniformly from the family at ρ (m/s): the space's
        uniform draws (`ScenarioSpace.sample`) scaled to ρ, set into base (default the
        template)."""
        thetas = self.space.sample(key, n)
        return jax.vmap(lambda theta: self.scenario(theta, rho, base))(thetas)

    def leaves(self, theta: Array, rho: float) -> dict:
        """{leaf path: list} of the free leaves of θ's scenario at ρ, in their units."""
        return self.space.to_dict(self.space.to_params(theta * self.factors(rho)))

    def check(self) -> None:
        """ValueError unless every scaled leaf is a `Real` leaf of the space whose box
        holds 0, and the reference is a finite ρ > 0."""
        domains = dict(zip(self.space.leaf_names, self.space.domains, strict=True))
        bad = [n for n in self.scaled if not isinstance(domains.get(n), Real)]
        if bad or not self.scaled:
            raise ValueError(
                f"{self.name}: scaled leaves must be Real leaves of its space "
                f"{sorted(domains)}, got {list(self.scaled)}"
            )
        if not (math.isfinite(self.reference) and self.reference > 0):
            raise ValueError(f"{self.name}: reference must be > 0 m/s, got {self.reference}")
        straddle = [n for n in self.scaled if not domains[n].low <= 0 <= domains[n].high]
        if straddle:  # else the box at ρ would not hold the boxes below it
            raise ValueError(f"{self.name}: the boxes of {straddle} must hold 0")


def sinusoids() -> SlipFamily:
    """`paper_box`: ρ is the bound on each channel's amplitude (|amp| ≤ ρ, |bias| ≤ ρ/4)."""
    return SlipFamily("sinusoids", paper_box(), ("slip.amp", "slip.bias"), 2.0)


def knots() -> SlipFamily:
    """`knot_box`: ρ is the bound on each knot's value (|value| ≤ ρ)."""
    return SlipFamily("knots", knot_box(), ("slip.knots",), 2.0)


def patches() -> SlipFamily:
    """`patch_box`: ρ is the bound on the patch's slip on each channel (|value| ≤ ρ)."""
    return SlipFamily("patches", patch_box(), ("slip.bias",), 2.0)


FAMILIES: dict[str, Callable[[], SlipFamily]] = {  # experiments.worst_case --margin
    "sinusoids": sinusoids,
    "knots": knots,
    "patches": patches,
}


class Probe(NamedTuple):
    """One search at one ρ.

    Attributes:
        rho: m/s.
        diverged: whether the search found a divergence.
        rollouts: what it spent, a restart's ascent step counted as `ASCENT_COST`
            rollouts; a search stops at its first divergence (`probe`).
        worst: the largest value of the attack's objective over its healthy rollouts
            (-inf if none).
        theta: (size,) the point of the divergence found (the first), else of the worst
            healthy value, in the family's reference coordinates: `SlipFamily.scenario`
            (theta, rho) is its scenario.
    """

    rho: float
    diverged: bool
    rollouts: float
    worst: float
    theta: np.ndarray


class Margin(NamedTuple):
    """What `margin` found for one family.

    Attributes:
        family: its name.
        rho: m/s, the margin: the largest ρ searched at which no divergence was found
            (0 if the search diverged at every ρ above 0).
        diverged_at: m/s, the smallest ρ at which one was found; None if none was, up
            to rho_max (the margin is then at least rho_max).
        probes: every `Probe`, in the order run.
    """

    family: str
    rho: float
    diverged_at: float | None
    probes: tuple[Probe, ...]


class Searcher(NamedTuple):
    """The compiled pieces of one family's attack, shared by every ρ.

    Attributes:
        evaluate: (thetas (n, size), ρ) -> (value, surrogate, diverged), each (n,).
        step: (thetas, opt_state, ρ) -> (thetas, opt_state, value, diverged): one
            projected ascent step of every row (`surrogate_step`), value and diverged
            at the rows before it.
        optimizer: the ascent's optax transformation.
    """

    evaluate: Callable
    step: Callable
    optimizer: optax.GradientTransformation


def searcher(attack: Attack, family: SlipFamily, lr: float = 0.2, base=None) -> Searcher:
    """The `Searcher` of `attack` over `family` (Adam at step `lr`, in the reference
    coordinates θ; base: the scenario whose leaves the family sets, default its
    template)."""
    family.check()

    def scores(thetas, rho):
        return scored(attack, jax.vmap(lambda theta: family.scenario(theta, rho, base))(thetas))

    optimizer = optax.adam(lr)
    return Searcher(
        jax.jit(scores), surrogate_step(scores, optimizer, family.space.project), optimizer
    )


def ascent_steps(budget: int, restarts: int) -> int:
    """The ascent steps of a `probe` of `budget` rollouts: the half that the uniform draws
    leave, at `ASCENT_COST` rollouts per restart and step."""
    return int((budget - budget // 2) // (restarts * ASCENT_COST))


def probe(search: Searcher, rho: float, draws, restarts: int, steps: int) -> Probe:
    """The search at ρ (m/s): the uniform `draws` (n, size), evaluated together (a
    divergence among them ends the probe after all n), then `steps` projected ascent
    steps from the `restarts` of them with the highest surrogate, which stop at the
    first step that finds a divergence. Every rollout counts 1, every restart's step
    `ASCENT_COST`."""
    rho_arg = jnp.asarray(rho, dtype=jnp.result_type(float))
    value, surrogate, diverged = map_chunks(lambda t: search.evaluate(t, rho_arg), draws, CHUNK)
    spent, found = float(len(draws)), _found(draws, value, diverged)
    if found.diverged:
        return Probe(rho, True, spent, found.worst, found.theta)
    starts = np.argsort(-np.nan_to_num(surrogate, nan=-np.inf), kind="stable")[:restarts]
    thetas, opt_state = ascent_start(search.optimizer, jnp.asarray(draws[starts]))
    for _ in range(steps):
        before = np.asarray(thetas)
        thetas, opt_state, value, lost = search.step(thetas, opt_state, rho_arg)
        spent += len(starts) * ASCENT_COST
        found = found.joined(_found(before, np.asarray(value), np.asarray(lost)))
        if found.diverged:
            break
    return Probe(rho, found.diverged, spent, found.worst, found.theta)


class _Found(NamedTuple):
    """What a search found so far: its first divergence, else its worst healthy value."""

    worst: float  # the largest healthy value (-inf if none)
    theta: np.ndarray  # the first divergence's point, else the worst healthy one's
    diverged: bool

    def joined(self, later: "_Found") -> "_Found":
        """What this search (which has found no divergence) and a later one found together."""
        theta = later.theta if later.diverged or later.worst > self.worst else self.theta
        return _Found(max(self.worst, later.worst), theta, later.diverged)


def _found(thetas: np.ndarray, values: np.ndarray, diverged: np.ndarray) -> _Found:
    """`_Found` of the rollouts at the rows of thetas (n, size); a NaN value is skipped."""
    healthy = np.where(diverged | np.isnan(values), -np.inf, values)
    if diverged.any():
        return _Found(float(healthy.max()), thetas[np.argmax(diverged)], True)
    return _Found(float(healthy.max()), thetas[np.argmax(healthy)], False)


def margin(
    attack: Attack,
    family: SlipFamily,
    key: Array,
    *,
    budget: int = 2048,
    rho_max: float = 8.0,
    resolution: float = 0.05,
    restarts: int = 4,
    lr: float = 0.2,
    base=None,
    done: Callable[[Probe], None] | None = None,
) -> Margin:
    """The robustness margin of `attack`'s controller and parameters on `family`.

    Searches ρ = rho_max first; if that finds a divergence, bisects [0, rho_max] until
    the bracket is at most `resolution` m/s wide. Each ρ gets a `probe` of `budget`
    rollouts: the same `budget // 2` uniform draws (seeded by `key`), then
    `ascent_steps(budget, restarts)` steps of `restarts` ascents (Adam, step `lr`).
    base: the scenario whose leaves the family sets (default its template; e.g. the
    template under a torque limit); done: called with each `Probe` as it ends (a
    progress display). A controller that diverges at every ρ gets margin 0. The same
    key gives the same margin on every machine.

    Raises:
        ValueError: for a budget that buys no ascent step, rho_max ≤ 0 or a resolution
            outside (0, rho_max).
    """
    if restarts < 1 or ascent_steps(budget, restarts) < 1:
        raise ValueError(
            f"a budget of {budget} rollouts buys no ascent step of {restarts} restarts after "
            f"its {budget // 2} uniform draws ({ASCENT_COST:g} rollouts a restart's step): "
            f"raise the budget to at least {2 * math.ceil(restarts * ASCENT_COST)}"
        )
    if not (0 < resolution < rho_max < math.inf):
        raise ValueError(f"need 0 < resolution < rho_max, got {resolution} and {rho_max}")
    search = searcher(attack, family, lr, base)
    draws = np.asarray(family.space.sample(key, budget // 2))
    steps, probes = ascent_steps(budget, restarts), []

    def diverges(rho):
        probes.append(probe(search, rho, draws, restarts, steps))
        if done is not None:
            done(probes[-1])
        return probes[-1].diverged

    low, high = bisect(diverges, rho_max, resolution)
    return Margin(family.name, low, high, tuple(probes))


def bisect(diverges: Callable[[float], bool], rho_max: float, resolution: float):
    """(low, high): diverges(rho_max) first; False there gives (rho_max, None). Otherwise
    [0, rho_max] is halved until high - low ≤ resolution, with diverges(high) True and
    diverges(low) False (low = 0 is not asked: at most a slip-free run)."""
    if not diverges(rho_max):
        return rho_max, None
    low, high = 0.0, rho_max
    while high - low > resolution:
        middle = (low + high) / 2
        low, high = (low, middle) if diverges(middle) else (middle, high)
    return low, high


def probe_line(family: str, probe: Probe) -> str:
    """A `Probe` in one line of a progress display."""
    what = "diverged" if probe.diverged else f"no divergence (worst {probe.worst:.4g})"
    return f"  {family} ρ = {probe.rho:.4g} m/s: {what}, {probe.rollouts:.0f} rollouts"


def margin_report(found: Margin, family: SlipFamily) -> dict:
    """`found` as JSON-ready values: each probe's θ as the family's free leaves at its ρ
    (`SlipFamily.leaves`), and "bounded": whether a divergence was found at all."""
    probes = [
        {**p._asdict(), "worst": finite_or_none(p.worst), "theta": family.leaves(p.theta, p.rho)}
        for p in found.probes
    ]
    report = {**found._asdict(), "probes": probes}
    return {**report, "bounded": found.diverged_at is not None}
