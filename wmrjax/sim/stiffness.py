"""How stiff the closed inner loop is for the RK4 step: `step_stiffness`.

Near s = v - v_c = 0 each controller's torque is τ ≈ τ₀ - G s (G: its
`inner_gain`), so the wheel speeds obey M ṡ ≈ -G s on the true robot and
relax at the rates λ of M⁻¹G. Fixed-step RK4 is stable on the negative real
axis only while λ·dt < RK4_REAL_LIMIT: past it the rollout's torque chatters
at the step (and a digital controller at that period would chatter too). The
robust controller's G = diag(K) + (Ŷ/κ)·I grows as Ŷ adapts, so a rollout can
start well inside the limit and end outside it: forward-mode tangents of such
a rollout grow without bound while its primal stays bounded.
"""

from jax import Array

from wmrjax._infra.numerics import safe_sqrt
from wmrjax.model.robot import RobotParams, mass_solve

RK4_REAL_LIMIT = 2.785  # λ·dt where RK4's stability region meets the negative real axis (2.7853)


def step_stiffness(gain: Array, robot: RobotParams, dt: float) -> Array:
    """dt × the fastest rate of M ṡ = -gain·s on `robot`, dimensionless.

    gain: (2, 2) N·m·s/rad, a controller's G near s = 0 (`Controller.inner_gain`,
    which states its sign); dt: s. It is the largest real part of the
    eigenvalues of M⁻¹·gain, times dt; compare it with RK4_REAL_LIMIT.
    """
    rate = mass_solve(robot, gain)  # M⁻¹ gain, column by column
    half_trace = (rate[0, 0] + rate[1, 1]) / 2
    det = rate[0, 0] * rate[1, 1] - rate[0, 1] * rate[1, 0]
    return dt * (half_trace + safe_sqrt(half_trace**2 - det))
