"""What an identification found, and the identified.json it writes."""

import dataclasses
from typing import NamedTuple

import numpy as np

from wmrjax._infra.numerics import finite_or_none
from wmrjax.identification.dynamics import DYNAMICS
from wmrjax.identification.prediction import Prediction
from wmrjax.identification.verdict import verdict
from wmrjax.identification.windows import DEFAULT_HOLD, STATE
from wmrjax.io.scenario_file import scenario_to_dict
from wmrjax.io.simulated_log import LogNoise
from wmrjax.model.robot import RobotParams
from wmrjax.model.scenario import Scenario
from wmrjax.search.scenario_space import ScenarioSpace


class LocalSolve(NamedTuple):
    """One of an identification's local solves, on the windows not held out.

    Attributes:
        label: where it started.
        cost: ½‖r‖² where it stopped (r: residuals over their noise).
        dynamics: (3,) kg·m², `DYNAMICS` of its robot.
        frequencies: rad/s, its fitted frequencies by entry name.
    """

    label: str
    cost: float
    dynamics: np.ndarray
    frequencies: dict


@dataclasses.dataclass
class Identification:
    """What `identify` found.

    space: the `ScenarioSpace` fitted; scenario: the base with the fitted leaves;
    names, estimate, stderr: per entry of the space (natural units; stderr inf where
    not identifiable); identifiable: (size,) bool; dynamics, dynamics_stderr: (3,)
    kg·m², `DYNAMICS` of the fitted robot; residual_rms: per channel of `STATE` in its
    units (m, rad, rad/s); residual_rms_sigma: the same over its noise level (≈ 1 for a
    model that explains the log); base_residual_rms_sigma: the same of the base, the
    residuals at its values and the windows' fitted states (no solver step of its own);
    prediction: the `PREDICTION_HORIZON` s predictions of the base and of the fit (None
    where the log holds no such segment whose torques it resolves); replay_t, replay:
    (K·W,) s and (K·W, 5), the windows' predictions; measured: the log's samples at
    those times; windows (fitted), windows_left_out (`Windows`), samples, evaluations:
    counts; wall_s: s; converged: whether the solver met a tolerance (not its evaluation
    limit); at_bound: (size,) bool, entries on their box (their standard errors do not
    hold there); solver: scipy's message; gaps_bridged, samples_left_out: `Windows`'
    counts (runs of dropped rows inside the fitted windows; logged samples not fitted);
    noise: the levels the residuals were weighed by; torque_hold: the torque between
    samples (`HOLDS`); starts: the `LocalSolve`s, best first not guaranteed (the verdict
    compares them); held_out_rms_sigma, fitted_rms_sigma: (5,) residual RMS over noise
    of the held-out windows (their states fitted, θ not) and of the fitted ones, before
    the last solve on every window (None: none held out); slip_model: what the slips
    were fitted as, and how; degrees_of_freedom: logged residuals less fitted entries.
    dynamics_stderr is inf where the dynamics
    depend on an entry that is not identifiable, NaN where they depend on no fitted entry.
    """

    space: ScenarioSpace
    scenario: Scenario
    names: tuple
    estimate: np.ndarray
    stderr: np.ndarray
    identifiable: np.ndarray
    dynamics: np.ndarray
    dynamics_stderr: np.ndarray
    residual_rms: np.ndarray
    residual_rms_sigma: np.ndarray
    base_residual_rms_sigma: np.ndarray
    prediction: Prediction | None
    replay_t: np.ndarray
    replay: np.ndarray
    measured: np.ndarray
    windows: int
    windows_left_out: int
    samples: int
    evaluations: int
    wall_s: float
    converged: bool
    at_bound: np.ndarray
    solver: str
    gaps_bridged: int = 0
    samples_left_out: int = 0
    noise: LogNoise = LogNoise()
    torque_hold: str = DEFAULT_HOLD
    starts: tuple = ()
    held_out_rms_sigma: np.ndarray | None = None
    fitted_rms_sigma: np.ndarray | None = None
    slip_model: str = ""
    degrees_of_freedom: int = 0

    def leaf_stderr(self) -> dict[str, np.ndarray]:
        """Standard errors by leaf path, shaped as the leaf (natural units)."""
        params, out, offset = self.space.params, {}, 0
        for name, shape in zip(params.leaf_names, params.shapes, strict=True):
            count = int(np.prod(shape))
            out[name] = self.stderr[offset : offset + count].reshape(shape)
            offset += count
        return out

    def robot_stderr(self) -> dict[str, float | None]:
        """The true robot's standard errors by `RobotParams` field; None: not fitted or
        not identifiable."""
        leaves = self.leaf_stderr()
        return {f: finite_or_none(leaves.get(f"robot.{f}")) for f in RobotParams._fields}

    def to_dict(self) -> dict:
        """What identified.json holds: the true robot as `robot` (SI units) with
        `robot_stderr`, `dynamics` with theirs, the slips and disturbance found, every
        fitted entry, the spread by leaf that the tuner draws from (`spread`), the
        residuals (the fit's and the base's), the predictions, the counts and the
        `verdict` (`load_identified` refuses a failed one); `scenario` is the whole
        scenario found."""
        found = scenario_to_dict(self.scenario)
        spread = {
            name: {"kind": domain.kind, "stderr": finite_or_none(value)}
            for (name, value), domain in zip(
                self.leaf_stderr().items(), self.space.params.domains, strict=True
            )
        }
        return {
            "robot": found["robot"],
            "robot_stderr": self.robot_stderr(),
            "dynamics": dict(zip(DYNAMICS, self.dynamics.tolist(), strict=True)),
            "dynamics_stderr": dict(
                zip(DYNAMICS, (finite_or_none(x) for x in self.dynamics_stderr), strict=True)
            ),
            "slip": found["slip"],
            "disturbance": found["disturbance"],
            "fitted": [
                {
                    "name": n,
                    "estimate": float(e),
                    "stderr": finite_or_none(s),
                    "identifiable": bool(i),
                    "at_bound": bool(b),
                }
                for n, e, s, i, b in zip(
                    self.names,
                    self.estimate,
                    self.stderr,
                    self.identifiable,
                    self.at_bound,
                    strict=True,
                )
            ],
            "spread": spread,
            "residual_rms": dict(zip(STATE, self.residual_rms.tolist(), strict=True)),
            "residual_rms_over_noise": dict(
                zip(STATE, self.residual_rms_sigma.tolist(), strict=True)
            ),
            "base_residual_rms_over_noise": dict(
                zip(STATE, self.base_residual_rms_sigma.tolist(), strict=True)
            ),
            "prediction": None if self.prediction is None else self.prediction._asdict(),
            "windows": self.windows,
            "windows_left_out": self.windows_left_out,
            "samples": self.samples,
            "samples_left_out": self.samples_left_out,
            "gaps_bridged": self.gaps_bridged,
            "noise_used": dict(zip(LogNoise._fields[:3], map(float, self.noise[:3]), strict=True)),
            "torque_hold": self.torque_hold,
            "slip_model": self.slip_model,
            "starts": [
                {
                    "label": s.label,
                    "cost": finite_or_none(s.cost),
                    "dynamics": dict(zip(DYNAMICS, np.asarray(s.dynamics).tolist(), strict=True)),
                    "frequencies": s.frequencies,
                }
                for s in self.starts
            ],
            "held_out_rms_over_noise": _by_channel(self.held_out_rms_sigma),
            "fitted_rms_over_noise": _by_channel(self.fitted_rms_sigma),
            "evaluations": self.evaluations,
            "converged": self.converged,
            "wall_time_s": self.wall_s,
            "solver": self.solver,
            "verdict": verdict(self)._asdict(),
            "scenario": found,
        }


def _by_channel(values) -> dict | None:
    """{channel of `STATE`: value}, None for None."""
    return None if values is None else dict(zip(STATE, np.asarray(values).tolist(), strict=True))
