"""A statistical certificate of a fixed controller over i.i.d. scenarios.

Every scenario of a batch runs the controller with fixed parameters and must meet a
`Spec`: no divergence (`wmrjax.Reason`), max ‖e‖ from `Spec.settle` on at most
`Spec.max_error`, and peak |τ| applied to a wheel at most `Spec.peak_torque`. With k
violations in N draws, P(violation) ≤ the Clopper–Pearson upper bound at confidence
1 - β (`violation_bound`); for k = 0 it is 1 - β^(1/N) ≤ ln(1/β)/N, so N ≥ ln(1/β)/ε
zero-violation draws (`sample_size`) give P(violation) ≤ ε. The bound holds only when
the draws are independent of how the parameters were chosen.
"""

import contextlib
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

from wmrjax._infra.devices import chunk_size, map_chunks
from wmrjax._infra.numerics import finite_or_none, worst_index
from wmrjax.control.protocol import Controller
from wmrjax.model.scenario import RANGE_FLOORS, SampleRanges, Scenario
from wmrjax.sim.costs import Costs
from wmrjax.sim.divergence import Reason
from wmrjax.sim.rollout import rollout_batch
from wmrjax.sim.settings import Settings

KINDS = ("diverged", "max_error", "peak_torque")  # the ways a scenario violates a `Spec`


class Spec(NamedTuple):
    """What every scenario must meet, besides not diverging.

    Attributes:
        max_error: m, bound on max ‖e‖ from `settle` on (met when ≤).
        peak_torque: N·m, bound on max |τ| applied to a wheel over the run (met when ≤).
        settle: s, where the max ‖e‖ starts counting.
    """

    max_error: float = 0.1
    peak_torque: float = 1000.0
    settle: float = 10.0

    def check(self, t_final: float) -> None:
        """Raise ValueError naming the field unless the bounds are > 0 and 0 ≤ settle < t_final."""
        for name in ("max_error", "peak_torque"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"spec.{name} must be > 0, got {value}")
        if not 0 <= self.settle < t_final:
            raise ValueError(
                f"spec.settle must be in [0, t_final = {t_final}) s, got {self.settle}"
            )


def _check_probability(name: str, value: float) -> None:
    if not 0 < value < 1:
        raise ValueError(f"{name} must be in (0, 1), got {value}")


def sample_size(epsilon: float, beta: float) -> int:
    """The N = ⌈ln(1/β)/ε⌉ zero-violation draws that give P(violation) ≤ ε at confidence 1 - β."""
    _check_probability("epsilon", epsilon)
    _check_probability("beta", beta)
    return math.ceil(math.log(1 / beta) / epsilon)


def violation_bound(k: int, n: int, beta: float) -> float:
    """Clopper–Pearson upper bound on P(violation) at confidence 1 - β after k violations
    in n i.i.d. draws; 1 - β^(1/n) for k = 0."""
    from scipy.stats import beta as beta_distribution  # here: `import wmrjax` need not load it

    _check_probability("beta", beta)
    if not 0 <= k <= n or n < 1:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k = {k}, n = {n}")
    if k == n:
        return 1.0
    return float(beta_distribution.ppf(1 - beta, k + 1, n - k))


def widen(ranges: SampleRanges, factor: float) -> SampleRanges:
    """`SampleRanges` with each (low, high) scaled by `factor` ≥ 1 about its midpoint, the
    low end clipped at its floor (`wmrjax.model.scenario.RANGE_FLOORS`)."""
    if not (math.isfinite(factor) and factor >= 1):
        raise ValueError(f"widen factor must be finite and >= 1, got {factor}")

    def scaled(name, pair):
        low, high = pair
        grow = (factor - 1) * (high - low) / 2  # 0 for factor 1: the ranges exactly
        return (max(low - grow, RANGE_FLOORS.get(name, -math.inf)), high + grow)

    return type(ranges)(*(scaled(n, p) for n, p in zip(ranges._fields, ranges, strict=True)))


def violations(costs: Costs, spec: Spec) -> dict[str, np.ndarray]:
    """Per kind in `KINDS`, a (N,) bool of the scenarios that violate `spec` that way.

    costs: `wmrjax.Costs` of N rollouts scored with `CostConfig(settle=spec.settle)`.
    A diverged rollout is judged on its healthy part too (a NaN max ‖e‖ is no violation).
    """
    max_error = np.asarray(costs.max_error_settled)
    return {
        "diverged": np.asarray(costs.diverged, bool),
        "max_error": np.nan_to_num(max_error, nan=-np.inf) > spec.max_error,
        "peak_torque": np.asarray(costs.peak_torque) > spec.peak_torque,
    }


def batch_costs(
    controller: Controller,
    params,
    scenarios: Scenario,
    settings: Settings | None = None,
    *,
    chunk: int,
    progress: Callable[[int], contextlib.AbstractContextManager] | None = None,
):
    """`wmrjax.rollout_batch` in batches of at most `chunk` scenarios (bounding memory).

    **Arguments:** controller, params, scenarios (a batch), settings (default
    `Settings()`): as in `rollout_batch`; chunk: scenarios per batch; progress: called
    with the count of scenarios once the program is compiled, it opens a progress display
    (a context manager whose value has `.update(count)`, called per batch done, e.g.
    tqdm's); None: no display.

    **Returns:** (`Costs` of NumPy arrays, compile time s, run time s). The batches are
    of equal size, the last padded (`wmrjax._infra.devices.map_chunks`), so one program
    is compiled (timed apart from the runs).
    """
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1 scenario, got {chunk}")
    n = jax.tree.leaves(scenarios)[0].shape[0]
    size = chunk_size(n, chunk)  # map_chunks's: every batch this size
    start = time.perf_counter()
    run = jax.jit(lambda p, batch: rollout_batch(controller, p, batch, settings).costs)
    run = run.lower(params, jax.tree.map(lambda x: x[:size], scenarios)).compile()
    compile_s, start = time.perf_counter() - start, time.perf_counter()
    display = contextlib.nullcontext() if progress is None else progress(n)
    with display as bar:
        done = None if bar is None else bar.update
        costs = map_chunks(lambda batch: run(params, batch), scenarios, chunk, done=done)
    return costs, compile_s, time.perf_counter() - start


def _scenario_summary(scenarios: Scenario, i: int) -> dict:
    """A few parameters of scenario i of a batch (of NumPy arrays): what to look at in a
    violation."""
    robot, estimate = scenarios.robot, scenarios.estimate
    return {
        "long_slip_amp_m_s": np.asarray(scenarios.slip.amp[i, :2]).tolist(),
        "lateral_slip_m_s": float(scenarios.slip.bias[i, 2]),
        "slip_on_off_s": [float(scenarios.slip.t_on[i]), float(scenarios.slip.t_off[i])],
        "disturbance_bias_Nm": np.asarray(scenarios.disturbance.bias[i]).tolist(),
        "model_mass_factor": float(estimate.m_g[i] / robot.m_g[i]),
        "target_speed_m_s": float(np.linalg.norm(scenarios.target.vel[i])),
        "heading0_rad": float(scenarios.pose0[i, 2]),
    }


def _worst(values: np.ndarray) -> dict:
    """The largest value and its scenario (`wmrjax._infra.numerics.worst_index`: NaN skipped,
    +inf the largest); None, None when every value is NaN."""
    index = worst_index(values)
    return {"value": None if index is None else float(values[index]), "index": index}


def certify(
    controller: Controller,
    params,
    scenarios: Scenario,
    spec: Spec,
    settings: Settings | None = None,
    *,
    epsilon: float = 0.01,
    beta: float = 1e-6,
    chunk: int = 512,
    progress: Callable[[int], contextlib.AbstractContextManager] | None = None,
) -> dict:
    """Check `spec` on every scenario of a batch and bound P(violation).

    **Arguments:** controller: a `wmrjax.Controller`; params: its parameters (fixed);
    scenarios: a batch drawn i.i.d., independently of how params were chosen; spec: what
    each must meet; settings: how each runs (default `Settings()`: RK4 at 1 ms over
    20 s), its cost's settle replaced by spec.settle; epsilon, beta: the certificate
    sought, P(violation) ≤ ε at confidence 1 - β; chunk, progress: as in `batch_costs`.

    **Returns:** a JSON-ready dict: n, violation counts by kind (`KINDS`, and
    "any"), the violating scenarios (index, kinds, divergence reason, metrics and
    `_scenario_summary`), the worst max ‖e‖ (m) and peak |τ| (N·m) with their
    indices, the bound at confidence 1 - β, whether the certificate holds, and
    the compile and run times in s.
    """
    settings = Settings() if settings is None else settings
    spec.check(settings.t_final)
    n_required = sample_size(epsilon, beta)
    settings = settings.replace(cost=settings.cost._replace(settle=spec.settle))
    costs, compile_s, run_s = batch_costs(
        controller, params, scenarios, settings, chunk=chunk, progress=progress
    )
    kinds = violations(costs, spec)
    violated = np.logical_or.reduce(list(kinds.values()))
    n, k = violated.size, int(violated.sum())
    bound = violation_bound(k, n, beta)
    drawn = jax.tree.map(np.asarray, scenarios)
    violating = [
        {
            "index": int(i),
            "kinds": [kind for kind in KINDS if kinds[kind][i]],
            "reason": Reason(int(costs.reason[i])).name,
            "t_diverged_s": finite_or_none(costs.t_diverged[i]),
            "max_error_m": finite_or_none(costs.max_error_settled[i]),
            "peak_torque_Nm": float(costs.peak_torque[i]),
            **_scenario_summary(drawn, int(i)),
        }
        for i in np.flatnonzero(violated)
    ]
    return {
        "n": n,
        "n_required": n_required,
        "violations": {"any": k, **{kind: int(v.sum()) for kind, v in kinds.items()}},
        "violating": violating,
        "worst": {
            "max_error_m": _worst(costs.max_error_settled),
            "peak_torque_Nm": _worst(costs.peak_torque),
            "first_divergence_s": finite_or_none(np.min(costs.t_diverged)),
        },
        "p_violation_bound": bound,
        "confidence": 1 - beta,
        "holds": k == 0 and n >= n_required,
        "bound_at_most_epsilon": bound <= epsilon,
        "wall_time_s": {"compile": compile_s, "run": run_s, "per_scenario": run_s / n},
    }
