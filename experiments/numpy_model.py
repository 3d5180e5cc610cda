"""The benchmark's baseline: the same closed loop written in plain NumPy, by hand.

What a user would write instead of wmrjax: the paper plant (kinematics (5),
dynamics (12) with the corrected Q) and the robust controller (15) + (19) with
the adaptive terms, smooth boundary layers and the C¹ dead zone, as batch-
vectorised NumPy arrays (one entry per scenario), v̇_c derived by hand (no
autodiff), and a Python loop over RK4 steps; slip windows with smooth edges
(smoothsteps over the ramp). It shares no code with wmrjax: agreeing with it is
an independent check of the simulator. No divergence handling: compare it on
scenarios that stay healthy.
"""

import numpy as np

ZETA1_GUARD = 1e-3  # m, as in wmrjax.control.kinematic_law


def scenario_arrays(scenario) -> dict:
    """A `wmrjax.Scenario` batch (leading axis n) as a dict of float64 NumPy arrays;
    slip knots (`wmrjax.with_knots`) are not modelled here."""
    if scenario.slip.knots is not None:
        raise ValueError("the NumPy model has no slip knots; use a scenario without them")
    leaves = {
        "slip": scenario.slip._asdict(),
        "dist": scenario.disturbance._asdict(),
        "target": scenario.target._asdict(),
        "robot": scenario.robot._asdict(),
        "est": scenario.estimate._asdict(),
    }
    out = {
        f"{g}_{k}": np.asarray(v, float)
        for g, d in leaves.items()
        for k, v in d.items()
        if v is not None  # the slip's knot fields
    }
    out["pose0"] = np.asarray(scenario.pose0, float)
    return out


def _mass(p, who):
    m_g, a, b, r = p[f"{who}_m_g"], p[f"{who}_a"], p[f"{who}_b"], p[f"{who}_r"]
    yaw = r**2 / (4 * b**2) * (p[f"{who}_i_g"] + 2 * p[f"{who}_i_d"])
    m11 = m_g * (r**2 / 4 + a**2 * r**2 / (4 * b**2)) + yaw + p[f"{who}_m_w"] * r**2
    return m11 + p[f"{who}_i_w"], m_g * (r**2 / 4 - a**2 * r**2 / (4 * b**2)) - yaw


def _edge(elapsed, ramp):
    """A smoothstep from 0 to 1 over `ramp` s (a step where ramp = 0), and its rate in 1/s."""
    width = np.where(ramp > 0, ramp, 1.0)
    u = np.clip(elapsed, 0.0, width) / width
    value = np.where(ramp > 0, u**2 * (3 - 2 * u), (elapsed > 0).astype(float))
    return value, np.where(ramp > 0, 6 * u * (1 - u) / width, 0.0)


def _dead_zone(sq, width):
    norm = np.sqrt(sq)
    u = np.clip(norm / width - 1.0, 0.0, 1.0)
    return norm * u**2 * (3.0 - 2.0 * u)


def derivative(t, y, p, gains):
    """Closed-loop rates of y (9, n): x, y, θ, φ̇_R, φ̇_L, Γ̂, Ŷ, ∫‖e‖², ∫‖τ‖²."""
    x, yy, th, wr, wl, gam, yh = y[:7]
    lam1, lam2, k1, k2, h, psi, vs, kappa = gains
    # time-only signals
    rise, rise_d = _edge(t - p["slip_t_on"], p["slip_ramp"])
    fall, fall_d = _edge(p["slip_t_off"] - t, p["slip_ramp"])
    window, window_d = (rise * fall)[:, None], (rise_d * fall - rise * fall_d)[:, None]
    sarg = p["slip_freq"] * t + p["slip_phase"]
    base = p["slip_bias"] + p["slip_amp"] * np.sin(sarg)
    slip_v = window * base
    slip_a = window_d * base + window * p["slip_amp"] * p["slip_freq"] * np.cos(sarg)
    dist = p["dist_bias"] + p["dist_amp"] * np.sin(p["dist_freq"] * t + p["dist_phase"])
    targ = p["target_freq"] * t + p["target_phase"]
    tsin, tcos = np.sin(targ), np.cos(targ)
    pos = p["target_p0"] + p["target_vel"] * t + p["target_amp"] * tsin
    vel = p["target_vel"] + p["target_amp"] * p["target_freq"] * tcos
    acc = -p["target_amp"] * p["target_freq"] ** 2 * tsin
    # controller (model "est", no slip knowledge)
    r_, b_, c_ = p["est_r"], p["est_b"], p["est_c"]
    c, s = np.cos(th), np.sin(th)
    th_d = r_ * (wr - wl) / (2 * b_)
    fw = r_ * (wr + wl) / 2
    dx, dy = pos[:, 0] - x, pos[:, 1] - yy
    dx_d, dy_d = vel[:, 0] - fw * c, vel[:, 1] - fw * s
    c_d, s_d = -s * th_d, c * th_d
    z1, z2 = c * dx + s * dy, -s * dx + c * dy
    z1_d = c_d * dx + c * dx_d + s_d * dy + s * dy_d
    z2_d = -s_d * dx - s * dx_d + c_d * dy + c * dy_d
    v1, v2 = c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1]
    v1_d = c_d * vel[:, 0] + c * acc[:, 0] + s_d * vel[:, 1] + s * acc[:, 1]
    v2_d = -s_d * vel[:, 0] - s * acc[:, 0] + c_d * vel[:, 1] + c * acc[:, 1]
    e1, e2 = z1 - c_, z2
    e_sq = e1**2 + e2**2
    gam_d = h * _dead_zone(e_sq, vs)
    inv = 1.0 / np.sqrt(e_sq + vs**2)
    inv_d = -(e1 * z1_d + e2 * z2_d) * inv**3
    chi1 = gam * e1 * inv
    chi2 = gam * e2 * inv
    chi1_d = gam_d * e1 * inv + gam * z1_d * inv + gam * e1 * inv_d
    chi2_d = gam_d * e2 * inv + gam * z2_d * inv + gam * e2 * inv_d
    rhs1, rhs2 = -lam1 * e1 - v1 - chi1, -lam2 * e2 - v2 - chi2
    rhs1_d, rhs2_d = -lam1 * z1_d - v1_d - chi1_d, -lam2 * z2_d - v2_d - chi2_d
    guarded = np.abs(z1) >= ZETA1_GUARD
    zg = np.where(guarded, z1, np.where(z1 < 0, -ZETA1_GUARD, ZETA1_GUARD))
    zg_d = np.where(guarded, z1_d, 0.0)
    diff = -2 * b_ * rhs2 / (r_ * zg)
    diff_d = -2 * b_ / r_ * (rhs2_d / zg - rhs2 * zg_d / zg**2)
    tot = z2 / b_ * diff - 2 * rhs1 / r_
    tot_d = (z2_d * diff + z2 * diff_d) / b_ - 2 * rhs1_d / r_
    vc1, vc2 = (tot + diff) / 2, (tot - diff) / 2
    vc1_d, vc2_d = (tot_d + diff_d) / 2, (tot_d - diff_d) / 2
    s1, s2 = wr - vc1, wl - vc2
    s_sq = s1**2 + s2**2
    y_d = psi * _dead_zone(s_sq, kappa)
    m11, m12 = _mass(p, "est")
    skew = p["est_m_g"] * p["est_a"] * r_**2 / (2 * b_) * th_d
    d_gain = yh / np.sqrt(s_sq + kappa**2)
    tau_r = -k1 * s1 + m11 * vc1_d + m12 * vc2_d + skew * vc2 - d_gain * s1
    tau_l = -k2 * s2 + m12 * vc1_d + m11 * vc2_d - skew * vc1 - d_gain * s2
    # plant (true robot, with slips and disturbance)
    m_g, a, b, r = p["robot_m_g"], p["robot_a"], p["robot_b"], p["robot_r"]
    gr, gl, eta = slip_v[:, 0], slip_v[:, 1], slip_v[:, 2]
    fwd = r * (wr + wl) / 2 + (gr + gl) / 2
    yaw = (r * (wr - wl) + gr - gl) / (2 * b)
    yaw_inertia = r / (4 * b**2) * (p["robot_i_g"] + 2 * p["robot_i_d"])
    q1 = m_g * r / 4 * (1 + a**2 / b**2) + yaw_inertia
    q2 = m_g * r / 4 * (1 - a**2 / b**2) - yaw_inertia
    skew_true = m_g * a * r**2 / (2 * b) * yaw  # B(v)v and Ω v together
    c_term = m_g * r / 2 * yaw * eta
    g_term = m_g * a * r / (2 * b) * slip_a[:, 2]
    n_r = tau_r - dist[:, 0] - skew_true * wl - q1 * slip_a[:, 0] - q2 * slip_a[:, 1]
    n_l = tau_l - dist[:, 1] + skew_true * wr - q2 * slip_a[:, 0] - q1 * slip_a[:, 1]
    n_r, n_l = n_r - c_term - g_term, n_l - c_term + g_term
    M11, M12 = _mass(p, "robot")
    det = M11**2 - M12**2
    return np.stack(
        [
            fwd * c - eta * s,
            fwd * s + eta * c,
            yaw,
            (M11 * n_r - M12 * n_l) / det,
            (M11 * n_l - M12 * n_r) / det,
            gam_d,
            y_d,
            e_sq,
            tau_r**2 + tau_l**2,
        ]
    )


def initial_state(p) -> np.ndarray:
    """(9, n): the robot at rest at pose0, both gains and both integrals at 0."""
    y = np.zeros((9, p["pose0"].shape[0]))
    y[:3] = p["pose0"].T
    return y


def rollout(p, gains, dt: float, n_steps: int) -> np.ndarray:
    """Fixed-step RK4 over n_steps; returns the final state (9, n)."""
    y = initial_state(p)
    for k in range(n_steps):
        t = k * dt
        k1 = derivative(t, y, p, gains)
        k2 = derivative(t + dt / 2, y + dt / 2 * k1, p, gains)
        k3 = derivative(t + dt / 2, y + dt / 2 * k2, p, gains)
        k4 = derivative(t + dt, y + dt * k3, p, gains)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y
