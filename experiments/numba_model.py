"""The benchmark's compiled baseline: the NumPy model's closed loop as scalar Numba code.

The same closed loop as `experiments.numpy_model` (the paper plant, the robust
controller with its adaptive terms, fixed-step RK4, no divergence handling, no
torque limits), written the way a user with Numba would: one compiled kernel,
`numba.prange` over the scenarios, and inside it each scenario integrates its
own RK4 steps on scalar locals, computing its time signals (slip window with
smoothstep edges, sinusoids, disturbance, target) from its own parameters. It
shares no code with wmrjax. It is scalar code: every scenario runs on one core
with no SIMD across the batch (the cores share the batch).

It comes in two forms, one closed-loop law (`_rates`) fed two ways. The full form
is a direct port of the model: its source evaluates, at every RK4 node, every
sinusoid's sine and cosine and the robots' constants (mass matrices, inertias;
LLVM may hoist some of these). The lean form is
what a user after speed writes: the constants once per scenario, and the sines and
cosines advanced from node to node by angle addition, evaluated exactly every
`BLOCK_STEPS` steps, as wmrjax itself computes them (`wmrjax.model.signals`).

Numba is an optional dependency (`pip install -e '.[bench]'`): this module
imports without it, `available()` says whether it is installed, and `rollout`
raises an ImportError naming the extra when it is not.
"""

import numpy as np

try:
    import numba
except ImportError:  # an optional extra: rollout says how to install it
    numba = None

ZETA1_GUARD = 1e-3  # m, as in wmrjax.control.kinematic_law
ROBOT_FIELDS = ("m_g", "i_g", "a", "c", "m_w", "i_w", "i_d", "b", "r")
LAYOUT = (  # (key of numpy_model.scenario_arrays, columns): the parameter table's column order
    ("slip_bias", 3),
    ("slip_amp", 3),
    ("slip_freq", 3),
    ("slip_phase", 3),
    ("slip_t_on", 1),
    ("slip_t_off", 1),
    ("slip_ramp", 1),
    ("dist_bias", 2),
    ("dist_amp", 2),
    ("dist_freq", 2),
    ("dist_phase", 2),
    ("target_p0", 2),
    ("target_vel", 2),
    ("target_amp", 2),
    ("target_freq", 2),
    ("target_phase", 2),
    *((f"robot_{field}", 1) for field in ROBOT_FIELDS),
    *((f"est_{field}", 1) for field in ROBOT_FIELDS),
    ("pose0", 3),
)
COLUMNS = tuple(key if width == 1 else f"{key}[{j}]" for key, width in LAYOUT for j in range(width))
INSTALL = "pip install -e '.[bench]'"


def _column(key: str) -> int:
    """Index of the first column of `key` in the parameter table."""
    return COLUMNS.index(key) if key in COLUMNS else COLUMNS.index(f"{key}[0]")


# first columns, read by the kernel as compile-time constants
SLIP_BIAS, SLIP_AMP, SLIP_FREQ, SLIP_PHASE = (
    _column(f"slip_{k}") for k in ("bias", "amp", "freq", "phase")
)
SLIP_T_ON, SLIP_T_OFF, SLIP_RAMP = (_column(f"slip_{k}") for k in ("t_on", "t_off", "ramp"))
DIST_BIAS, DIST_AMP, DIST_FREQ, DIST_PHASE = (
    _column(f"dist_{k}") for k in ("bias", "amp", "freq", "phase")
)
TARGET_P0, TARGET_VEL, TARGET_AMP, TARGET_FREQ, TARGET_PHASE = (
    _column(f"target_{k}") for k in ("p0", "vel", "amp", "freq", "phase")
)
ROBOT, EST, POSE0 = _column("robot_m_g"), _column("est_m_g"), _column("pose0")
BLOCK_STEPS = 100  # the lean form's steps between exact sines, as wmrjax.sim.rollout's
M_G, I_G, A, C, M_W, I_W, I_D, B, R = range(len(ROBOT_FIELDS))  # offsets in a robot's columns


def available() -> bool:
    """Whether Numba is installed."""
    return numba is not None


def _scalar(fn):
    """fn compiled by Numba, in float64 with IEEE semantics (no fastmath), and inlined into
    its callers (without it, the calls between these small functions cost the full form
    14–21 % of its speed: docs/performance.md); Python without Numba."""
    return fn if numba is None else numba.njit(fastmath=False, cache=True, inline="always")(fn)


def _one_scenario(fn):
    """As `_scalar`, but called, not inlined: a scenario's whole rollout, called once per
    scenario from a `_parallel` loop (inlined there, it trips Numba's parallel analysis)."""
    return fn if numba is None else numba.njit(fastmath=False, cache=True)(fn)


def _parallel(fn):
    """As `_one_scenario`, with `numba.prange` loops run across the cores."""
    return fn if numba is None else numba.njit(parallel=True, fastmath=False, cache=True)(fn)


def parameter_table(arrays: dict) -> np.ndarray:
    """(n, len(COLUMNS)) float64, C-contiguous: `numpy_model.scenario_arrays(...)` as one table."""
    n = arrays["pose0"].shape[0]
    blocks = [np.reshape(arrays[key], (n, width)) for key, width in LAYOUT]
    return np.ascontiguousarray(np.concatenate(blocks, axis=1), dtype=np.float64)


def rollout(
    table: np.ndarray, gains: np.ndarray, dt: float, n_steps: int, lean: bool = False
) -> np.ndarray:
    """Fixed-step RK4 over n_steps of dt s from rest at pose0; the final state (9, n):
    x, y, θ, φ̇_R, φ̇_L, Γ̂, Ŷ, ∫‖e‖², ∫‖τ‖², as `numpy_model.rollout` returns it.

    table: `parameter_table(...)`; gains: the 8 gains lam1, lam2, k1, k2, h, psi, vs, kappa.
    lean: False, the full form, a direct port of the model (every signal's sine and the
    robots' constants computed at every RK4 node); True, the lean form that a user after
    speed writes: the constants once per scenario, the sinusoids advanced to each node by
    angle addition and evaluated exactly every `BLOCK_STEPS` steps, as wmrjax does.
    """
    table = np.ascontiguousarray(table, dtype=np.float64)
    gains = np.ascontiguousarray(gains, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != len(COLUMNS) or gains.shape != (8,):
        raise ValueError(f"need a table (n, {len(COLUMNS)}) and 8 gains")
    if numba is None:
        raise ImportError(f"the Numba baseline needs numba: {INSTALL}")
    kernel = _lean_kernel if lean else _rollout_kernel
    return kernel(table, gains, float(dt), int(n_steps))


@_scalar
def _edge(elapsed, ramp):
    """A smoothstep from 0 to 1 over `ramp` s (a step where ramp = 0), and its rate in 1/s."""
    if ramp > 0:
        u = min(max(elapsed, 0.0), ramp) / ramp
        return u**2 * (3 - 2 * u), 6 * u * (1 - u) / ramp
    return (1.0 if elapsed > 0 else 0.0), 0.0


@_scalar
def _dead_zone(sq, width):
    """C¹ dead zone of the norm sqrt(sq): 0 below width, the norm above 2 width."""
    norm = np.sqrt(sq)
    u = min(max(norm / width - 1.0, 0.0), 1.0)
    return norm * u**2 * (3.0 - 2.0 * u)


@_scalar
def _mass(p, who):
    """(M11, M12) of the robot whose columns start at `who`, kg m²."""
    m_g, a, b, r = p[who + M_G], p[who + A], p[who + B], p[who + R]
    yaw = r**2 / (4 * b**2) * (p[who + I_G] + 2 * p[who + I_D])
    m11 = m_g * (r**2 / 4 + a**2 * r**2 / (4 * b**2)) + yaw + p[who + M_W] * r**2
    return m11 + p[who + I_W], m_g * (r**2 / 4 - a**2 * r**2 / (4 * b**2)) - yaw


@_scalar
def _arguments(p, t, phased):
    """The arguments ω·t (+ φ where phased) of the 7 sinusoids, rad: the slips γ̇_R, γ̇_L,
    η̇, the disturbance on each wheel, the target's x and y."""
    slip = (p[SLIP_PHASE], p[SLIP_PHASE + 1], p[SLIP_PHASE + 2]) if phased else (0.0, 0.0, 0.0)
    dist = (p[DIST_PHASE], p[DIST_PHASE + 1]) if phased else (0.0, 0.0)
    target = (p[TARGET_PHASE], p[TARGET_PHASE + 1]) if phased else (0.0, 0.0)
    return (
        p[SLIP_FREQ] * t + slip[0],
        p[SLIP_FREQ + 1] * t + slip[1],
        p[SLIP_FREQ + 2] * t + slip[2],
        p[DIST_FREQ] * t + dist[0],
        p[DIST_FREQ + 1] * t + dist[1],
        p[TARGET_FREQ] * t + target[0],
        p[TARGET_FREQ + 1] * t + target[1],
    )


@_scalar
def _sines(a):
    """The sines of a 7-tuple of angles, rad."""
    return (
        np.sin(a[0]),
        np.sin(a[1]),
        np.sin(a[2]),
        np.sin(a[3]),
        np.sin(a[4]),
        np.sin(a[5]),
        np.sin(a[6]),
    )


@_scalar
def _sin_cos(a):
    """(sines, cosines) of a 7-tuple of angles, rad."""
    cosines = (np.cos(a[0]), np.cos(a[1]), np.cos(a[2]), np.cos(a[3]))
    return _sines(a), cosines + (np.cos(a[4]), np.cos(a[5]), np.cos(a[6]))


@_scalar
def _slip(p, j, window, window_d, sn, cs):
    """Slip component j (m/s) and its rate (m/s²), inside the window, from the sine and
    cosine of its argument."""
    base = p[SLIP_BIAS + j] + p[SLIP_AMP + j] * sn
    rate = window_d * base + window * p[SLIP_AMP + j] * p[SLIP_FREQ + j] * cs
    return window * base, rate


@_scalar
def _target(p, t, j, sn, cs):
    """Target coordinate j at t: position (m), velocity (m/s), acceleration (m/s²)."""
    amp, freq = p[TARGET_AMP + j], p[TARGET_FREQ + j]
    pos = p[TARGET_P0 + j] + p[TARGET_VEL + j] * t + amp * sn
    return pos, p[TARGET_VEL + j] + amp * freq * cs, -amp * freq**2 * sn


@_scalar
def _signals(p, t, sn, cs):
    """The time-only inputs at t, from the sines and cosines of `_arguments(p, t, True)`:
    slips γ̇_R, γ̇_L, η̇ (m/s) each with its rate (m/s²); the target's x and y, each as
    position (m), velocity (m/s), acceleration (m/s²); the disturbance on each wheel (N m).
    """
    rise, rise_d = _edge(t - p[SLIP_T_ON], p[SLIP_RAMP])
    fall, fall_d = _edge(p[SLIP_T_OFF] - t, p[SLIP_RAMP])
    window, window_d = rise * fall, rise_d * fall - rise * fall_d
    gr, gr_a = _slip(p, 0, window, window_d, sn[0], cs[0])
    gl, gl_a = _slip(p, 1, window, window_d, sn[1], cs[1])
    eta, eta_a = _slip(p, 2, window, window_d, sn[2], cs[2])
    px, vx, ax = _target(p, t, 0, sn[5], cs[5])
    py, vy, ay = _target(p, t, 1, sn[6], cs[6])
    dist_r = p[DIST_BIAS] + p[DIST_AMP] * sn[3]
    dist_l = p[DIST_BIAS + 1] + p[DIST_AMP + 1] * sn[4]
    return gr, gr_a, gl, gl_a, eta, eta_a, px, vx, ax, py, vy, ay, dist_r, dist_l


@_scalar
def _constants(p):
    """What the closed loop's rates take from the robots alone: the controller's model
    (r, b, c, M11, M12, the skew term's coefficient) and the true robot's (r, b, the
    slip-acceleration inertias q1, q2, the coefficients of the skew, lateral-slip and
    lateral-acceleration terms, M11, M12, det M)."""
    r_, b_ = p[EST + R], p[EST + B]
    m11, m12 = _mass(p, EST)
    skew_k = p[EST + M_G] * p[EST + A] * r_**2 / (2 * b_)
    m_g, a, b, r = p[ROBOT + M_G], p[ROBOT + A], p[ROBOT + B], p[ROBOT + R]
    yaw_inertia = r / (4 * b**2) * (p[ROBOT + I_G] + 2 * p[ROBOT + I_D])
    q1 = m_g * r / 4 * (1 + a**2 / b**2) + yaw_inertia
    q2 = m_g * r / 4 * (1 - a**2 / b**2) - yaw_inertia
    big, small = _mass(p, ROBOT)
    return (
        r_, b_, p[EST + C], m11, m12, skew_k,
        r, b, q1, q2, m_g * a * r**2 / (2 * b), m_g * r / 2, m_g * a * r / (2 * b),
        big, small, big**2 - small**2,
    )  # fmt: skip


@_scalar
def _rates(state, sig, consts, g):
    """Closed-loop rates of the 9-tuple state, as a 9-tuple (numpy_model.derivative), from
    the `_signals` `sig`, the `_constants` `consts` and the gains `g`."""
    x, yy, th, wr, wl, gam, yh = state[:7]
    lam1, lam2, k1, k2, h, psi, vs, kappa = g
    gr, gr_a, gl, gl_a, eta, eta_a, px, vx, ax, py, vy, ay, dist_r, dist_l = sig
    r_, b_, c_, m11, m12, skew_k, r, b, q1, q2, skew_true_k, c_k, g_k, big, small, det = consts
    # controller (model "est", no slip knowledge)
    c, s = np.cos(th), np.sin(th)
    th_d = r_ * (wr - wl) / (2 * b_)
    fw = r_ * (wr + wl) / 2
    dx, dy = px - x, py - yy
    dx_d, dy_d = vx - fw * c, vy - fw * s
    c_d, s_d = -s * th_d, c * th_d
    z1, z2 = c * dx + s * dy, -s * dx + c * dy
    z1_d = c_d * dx + c * dx_d + s_d * dy + s * dy_d
    z2_d = -s_d * dx - s * dx_d + c_d * dy + c * dy_d
    v1, v2 = c * vx + s * vy, -s * vx + c * vy
    v1_d = c_d * vx + c * ax + s_d * vy + s * ay
    v2_d = -s_d * vx - s * ax + c_d * vy + c * ay
    e1, e2 = z1 - c_, z2
    e_sq = e1**2 + e2**2
    gam_d = h * _dead_zone(e_sq, vs)
    inv = 1.0 / np.sqrt(e_sq + vs**2)
    inv_d = -(e1 * z1_d + e2 * z2_d) * inv**3
    chi1, chi2 = gam * e1 * inv, gam * e2 * inv
    chi1_d = gam_d * e1 * inv + gam * z1_d * inv + gam * e1 * inv_d
    chi2_d = gam_d * e2 * inv + gam * z2_d * inv + gam * e2 * inv_d
    rhs1, rhs2 = -lam1 * e1 - v1 - chi1, -lam2 * e2 - v2 - chi2
    rhs1_d, rhs2_d = -lam1 * z1_d - v1_d - chi1_d, -lam2 * z2_d - v2_d - chi2_d
    if abs(z1) >= ZETA1_GUARD:
        zg, zg_d = z1, z1_d
    else:
        zg, zg_d = (-ZETA1_GUARD if z1 < 0 else ZETA1_GUARD), 0.0
    diff = -2 * b_ * rhs2 / (r_ * zg)
    diff_d = -2 * b_ / r_ * (rhs2_d / zg - rhs2 * zg_d / zg**2)
    tot = z2 / b_ * diff - 2 * rhs1 / r_
    tot_d = (z2_d * diff + z2 * diff_d) / b_ - 2 * rhs1_d / r_
    vc1, vc2 = (tot + diff) / 2, (tot - diff) / 2
    vc1_d, vc2_d = (tot_d + diff_d) / 2, (tot_d - diff_d) / 2
    s1, s2 = wr - vc1, wl - vc2
    s_sq = s1**2 + s2**2
    y_d = psi * _dead_zone(s_sq, kappa)
    skew = skew_k * th_d
    d_gain = yh / np.sqrt(s_sq + kappa**2)
    tau_r = -k1 * s1 + m11 * vc1_d + m12 * vc2_d + skew * vc2 - d_gain * s1
    tau_l = -k2 * s2 + m12 * vc1_d + m11 * vc2_d - skew * vc1 - d_gain * s2
    # plant (true robot, with slips and disturbance)
    fwd = r * (wr + wl) / 2 + (gr + gl) / 2
    yaw = (r * (wr - wl) + gr - gl) / (2 * b)
    skew_true = skew_true_k * yaw  # B(v)v and Ω v together
    c_term = c_k * yaw * eta
    g_term = g_k * eta_a
    n_r = tau_r - dist_r - skew_true * wl - q1 * gr_a - q2 * gl_a
    n_l = tau_l - dist_l + skew_true * wr - q2 * gr_a - q1 * gl_a
    n_r, n_l = n_r - c_term - g_term, n_l - c_term + g_term
    return (
        fwd * c - eta * s,
        fwd * s + eta * c,
        yaw,
        (big * n_r - small * n_l) / det,
        (big * n_l - small * n_r) / det,
        gam_d,
        y_d,
        e_sq,
        tau_r**2 + tau_l**2,
    )


@_scalar
def _derivative(t, state, p, g):
    """Closed-loop rates of the 9-tuple state at t, as a 9-tuple (numpy_model.derivative):
    the full form, every signal's sine and the robots' constants computed anew."""
    a = _arguments(p, t, True)
    sn = _sines(a)
    # the disturbance's cosines (3, 4) enter no signal: the full form skips them
    cs = (np.cos(a[0]), np.cos(a[1]), np.cos(a[2]), 0.0, 0.0, np.cos(a[5]), np.cos(a[6]))
    return _rates(state, _signals(p, t, sn, cs), _constants(p), g)


@_scalar
def _moved(y, k, a):
    """y + a k on 9-tuples."""
    return (
        y[0] + a * k[0],
        y[1] + a * k[1],
        y[2] + a * k[2],
        y[3] + a * k[3],
        y[4] + a * k[4],
        y[5] + a * k[5],
        y[6] + a * k[6],
        y[7] + a * k[7],
        y[8] + a * k[8],
    )


@_scalar
def _rk4_step(t, y, p, g, dt):
    """One RK4 step of dt s from (t, y), as numpy_model.rollout takes it."""
    k1 = _derivative(t, y, p, g)
    k2 = _derivative(t + dt / 2, _moved(y, k1, dt / 2), p, g)
    k3 = _derivative(t + dt / 2, _moved(y, k2, dt / 2), p, g)
    k4 = _derivative(t + dt, _moved(y, k3, dt), p, g)
    return _moved(y, _moved(_moved(_moved(k1, k2, 2.0), k3, 2.0), k4, 1.0), dt / 6)


@_one_scenario
def _full_rollout(p, gains, dt, n_steps):
    """One scenario's final state, the full form."""
    y = (p[POSE0], p[POSE0 + 1], p[POSE0 + 2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(n_steps):
        y = _rk4_step(k * dt, y, p, gains, dt)
    return y


@_parallel
def _rollout_kernel(table, gains, dt, n_steps):
    """`rollout` compiled: the scenarios across the cores, each on scalar locals."""
    n = table.shape[0]
    out = np.empty((9, n))
    for i in numba.prange(n):
        y = _full_rollout(table[i], gains, dt, n_steps)
        for j in range(9):
            out[j, i] = y[j]
    return out


@_scalar
def _rotated(sn, cs, rotation):
    """The sines and cosines of 7 angles plus the rotation's, by angle addition."""
    rs, rc = rotation
    return (
        (
            sn[0] * rc[0] + cs[0] * rs[0], sn[1] * rc[1] + cs[1] * rs[1],
            sn[2] * rc[2] + cs[2] * rs[2], sn[3] * rc[3] + cs[3] * rs[3],
            sn[4] * rc[4] + cs[4] * rs[4], sn[5] * rc[5] + cs[5] * rs[5],
            sn[6] * rc[6] + cs[6] * rs[6],
        ),
        (
            cs[0] * rc[0] - sn[0] * rs[0], cs[1] * rc[1] - sn[1] * rs[1],
            cs[2] * rc[2] - sn[2] * rs[2], cs[3] * rc[3] - sn[3] * rs[3],
            cs[4] * rc[4] - sn[4] * rs[4], cs[5] * rc[5] - sn[5] * rs[5],
            cs[6] * rc[6] - sn[6] * rs[6],
        ),
    )  # fmt: skip


@_scalar
def _lean_step(t, y, p, consts, g, dt, sn, cs, by_half, by_step):
    """One RK4 step of dt s from (t, y), the sinusoids' sines and cosines at t given and
    rotated by `by_half` and `by_step` (those of ω·dt/2 and ω·dt) to the later nodes;
    the next state, and the sines and cosines at t + dt."""
    middle, end = _rotated(sn, cs, by_half), _rotated(sn, cs, by_step)
    at_middle = _signals(p, t + dt / 2, middle[0], middle[1])
    k1 = _rates(y, _signals(p, t, sn, cs), consts, g)
    k2 = _rates(_moved(y, k1, dt / 2), at_middle, consts, g)
    k3 = _rates(_moved(y, k2, dt / 2), at_middle, consts, g)
    k4 = _rates(_moved(y, k3, dt), _signals(p, t + dt, end[0], end[1]), consts, g)
    return _moved(y, _moved(_moved(_moved(k1, k2, 2.0), k3, 2.0), k4, 1.0), dt / 6), end


@_one_scenario
def _lean_rollout(p, gains, dt, n_steps):
    """One scenario's final state, the lean form: its constants and rotations computed
    once, its sines anew every block."""
    consts = _constants(p)
    by_half = _sin_cos(_arguments(p, dt / 2, False))
    by_step = _sin_cos(_arguments(p, dt, False))
    y = (p[POSE0], p[POSE0 + 1], p[POSE0 + 2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for start in range(0, n_steps, BLOCK_STEPS):
        sn, cs = _sin_cos(_arguments(p, start * dt, True))
        for step in range(start, min(start + BLOCK_STEPS, n_steps)):
            y, (sn, cs) = _lean_step(step * dt, y, p, consts, gains, dt, sn, cs, by_half, by_step)
    return y


@_parallel
def _lean_kernel(table, gains, dt, n_steps):
    """`rollout(..., lean=True)` compiled: the scenarios across the cores, each on scalar
    locals."""
    n = table.shape[0]
    out = np.empty((9, n))
    for i in numba.prange(n):
        y = _lean_rollout(table[i], gains, dt, n_steps)
        for j in range(9):
            out[j, i] = y[j]
    return out
