"""The closed loop: one compiled time loop composing the per-equation kernels.

Data flow of one control step at t_k = k·dt (report equation numbers in brackets):

    reference (35, 36) → estimate seam → tracking error (33) → kinematic law (45, 46 |
    49-51) → command rate from (34) and (51) → torque law (55, 56) → saturation →
    plant step (26, 28) with the torque held over [t_k, t_k+1) → neuron step (51).

The controller only reads the estimate seam (``x_hat …``); with the oracle estimator it is
the true state.  In the kinematic mode the plant is the unicycle (26) driven by v = v_r,
ω = ω_r at every integrator stage: the continuous closed loop of the stability argument
(61)-(65), in which V1 (52) is non-increasing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from neurotrack.control.backstepping import (
    kinematic_command,
    kinematic_command_rate,
    lyapunov_v1,
    shunting_rate,
    shunting_step,
)
from neurotrack.control.torque import lyapunov_v2, torque_law
from neurotrack.control.tracking_error import error_rates, tracking_error, wrap_angle
from neurotrack.model import dynamics_rhs, saturate_torques, unicycle_rates
from neurotrack.params import (
    BIOINSPIRED,
    CONVENTIONAL,
    DIST_CONSTANT,
    DIST_NONE,
    DIST_SINUSOID,
    DIST_STEP,
    DYNAMIC,
    EULER,
    KINEMATIC,
    ORACLE,
    RK4,
    Disturbance,
    Gains,
    Robot,
    Sim,
)
from neurotrack.reference import reference_from_config, reference_state
from neurotrack.result import COLUMNS, Result

_COL = {name: i for i, name in enumerate(COLUMNS)}
# Column indices as module constants: numba freezes them into the compiled loop.
C_T, C_X, C_Y, C_TH, C_V, C_W = (_COL[c] for c in ("t", "x", "y", "theta", "v", "omega"))
C_XR, C_YR, C_THR, C_VR, C_WR = (_COL[c] for c in
                                 ("x_ref", "y_ref", "theta_ref", "v_ref", "omega_ref"))
C_ED, C_EL, C_ETH = (_COL[c] for c in ("e_d", "e_l", "e_theta"))
C_VC, C_WC, C_VCD, C_WCD = (_COL[c] for c in
                            ("v_cmd", "omega_cmd", "v_cmd_dot", "omega_cmd_dot"))
C_TR, C_TL, C_VS, C_V1, C_V2 = (_COL[c] for c in ("tau_r", "tau_l", "v_s", "V1", "V2"))
N_COLUMNS = len(COLUMNS)


class SimulationError(RuntimeError):
    """The closed loop produced a non-finite state (a diverging run)."""


@njit(cache=True)
def closed_loop_rhs(t, z, tau_r, tau_l, robot, gains, ref, dist, mode):
    """Right-hand side of the plant being integrated.

    Dynamic mode: the robot dynamics (26), (28) with the torques held.  Kinematic mode:
    the unicycle (26) with v = v_r, ω = ω_r from the law evaluated at (t, z) (45-46 or
    49-50) and the neuron (51) integrated alongside.

    Parameters
    ----------
    t : float
        Time, s.
    z : tuple of 6 float
        (x, y, θ, v, ω, v_s), see ``neurotrack.model``.
    tau_r, tau_l : float
        Held wheel torques, N·m (dynamic mode).
    robot, gains, ref, dist, mode
        The loop's configuration records.

    Returns
    -------
    tuple of 6 float
        ż.
    """
    if mode == KINEMATIC:
        x_d, y_d, th_d, v_d, w_d, _, _ = reference_state(ref, t)
        e_d, e_l, e_th = tracking_error(z[0], z[1], z[2], x_d, y_d, th_d)
        v_r, w_r = kinematic_command(gains, e_d, e_l, e_th, z[5], v_d, w_d)
        vs_dot = 0.0
        if gains.kind == BIOINSPIRED:
            vs_dot = shunting_rate(z[5], e_d, gains.a1, gains.b1, gains.d1)
        xd, yd, thd = unicycle_rates(z[2], v_r, w_r)
        return xd, yd, thd, 0.0, 0.0, vs_dot
    return dynamics_rhs(t, z, tau_r, tau_l, robot, dist)


@njit(cache=True)
def _axpy(z, h, k):
    return (z[0] + h * k[0], z[1] + h * k[1], z[2] + h * k[2],
            z[3] + h * k[3], z[4] + h * k[4], z[5] + h * k[5])


@njit(cache=True)
def integrate_step(method, t, z, dt, tau_r, tau_l, robot, gains, ref, dist, mode):
    """One step of the plant ODE: classical RK4 or forward Euler.

    RK4: z₊ = z + dt/6 (k1 + 2k2 + 2k3 + k4) with the stages at t, t + dt/2, t + dt/2,
    t + dt (global error O(dt⁴)); Euler: z₊ = z + dt·f(t, z) (O(dt)).

    Parameters
    ----------
    method : int
        ``RK4`` or ``EULER``.
    t, dt : float
        Step start and length, s.
    z : tuple of 6 float
        State at t.
    tau_r, tau_l, robot, gains, ref, dist, mode
        As for :func:`closed_loop_rhs`.

    Returns
    -------
    tuple of 6 float
        State at t + dt.
    """
    k1 = closed_loop_rhs(t, z, tau_r, tau_l, robot, gains, ref, dist, mode)
    if method == EULER:
        return _axpy(z, dt, k1)
    h = 0.5 * dt
    k2 = closed_loop_rhs(t + h, _axpy(z, h, k1), tau_r, tau_l, robot, gains, ref, dist, mode)
    k3 = closed_loop_rhs(t + h, _axpy(z, h, k2), tau_r, tau_l, robot, gains, ref, dist, mode)
    k4 = closed_loop_rhs(t + dt, _axpy(z, dt, k3), tau_r, tau_l, robot, gains, ref, dist, mode)
    s = dt / 6.0
    return (z[0] + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            z[1] + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            z[2] + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            z[3] + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            z[4] + s * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            z[5] + s * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]))


@njit(cache=True)
def run_loop(robot, gains, ref, dist, sim, z0, log):
    """The closed-loop time loop; fills ``log`` row by row.

    Parameters
    ----------
    robot : Robot
    gains : Gains
    ref : Reference
    dist : Disturbance
    sim : Sim
    z0 : tuple of 6 float
        Initial (x, y, θ, v, ω, v_s).
    log : ndarray, shape (n_steps + 1, N_COLUMNS)
        Output, columns as ``neurotrack.result.COLUMNS``; row k is t_k = k·dt.

    Returns
    -------
    int
        Rows written: ``n_steps + 1``, or fewer if the state became non-finite.
    """
    z = z0
    dt = sim.dt
    n = sim.n_steps
    bio = gains.kind == BIOINSPIRED
    for k in range(n + 1):
        t = k * dt
        x_d, y_d, th_d, v_d, w_d, vd_dot, wd_dot = reference_state(ref, t)
        # Estimator seam: the controller reads only these five numbers.
        x_h, y_h, th_h, v_h, w_h = z[0], z[1], z[2], z[3], z[4]
        v_s = z[5]
        e_d, e_l, e_th = tracking_error(x_h, y_h, th_h, x_d, y_d, th_d)
        v_r, w_r = kinematic_command(gains, e_d, e_l, e_th, v_s, v_d, w_d)
        if sim.mode == KINEMATIC:
            v_h, w_h = v_r, w_r
            z = (z[0], z[1], z[2], v_r, w_r, v_s)
        de_d, de_l, de_th = error_rates(e_d, e_l, e_th, v_h, w_h, v_d, w_d)
        vr_dot, wr_dot, _ = kinematic_command_rate(gains, e_d, e_l, e_th, de_d, de_l, de_th,
                                                   v_s, v_d, vd_dot, wd_dot)
        if sim.mode == DYNAMIC:
            tau_r, tau_l = torque_law(v_r, w_r, vr_dot, wr_dot, v_h, w_h, robot,
                                      gains.c4, gains.c5)
            tau_r, tau_l = saturate_torques(tau_r, tau_l, robot.torque_limit)
        else:
            tau_r, tau_l = math.nan, math.nan
        v1 = lyapunov_v1(gains, e_d, e_l, e_th, v_s)
        row = log[k]
        row[C_T] = t
        row[C_X] = z[0]
        row[C_Y] = z[1]
        row[C_TH] = z[2]
        row[C_V] = z[3]
        row[C_W] = z[4]
        row[C_XR] = x_d
        row[C_YR] = y_d
        row[C_THR] = th_d
        row[C_VR] = v_d
        row[C_WR] = w_d
        row[C_ED] = e_d
        row[C_EL] = e_l
        row[C_ETH] = e_th
        row[C_VC] = v_r
        row[C_WC] = w_r
        row[C_VCD] = vr_dot
        row[C_WCD] = wr_dot
        row[C_TR] = tau_r
        row[C_TL] = tau_l
        row[C_VS] = v_s
        row[C_V1] = v1
        row[C_V2] = lyapunov_v2(v1, v_r, w_r, z[3], z[4])
        if k == n:
            break
        z = integrate_step(sim.integrator, t, z, dt, tau_r, tau_l, robot, gains, ref, dist,
                           sim.mode)
        if sim.mode == DYNAMIC:
            v_s = shunting_step(v_s, e_d, dt, gains.a1, gains.b1, gains.d1) if bio else 0.0
        else:
            v_s = z[5]
        z = (z[0], z[1], wrap_angle(z[2]), z[3], z[4], v_s)
        if not (math.isfinite(z[0]) and math.isfinite(z[1]) and math.isfinite(z[2])
                and math.isfinite(z[3]) and math.isfinite(z[4]) and math.isfinite(z[5])):
            return k + 1
    return n + 1


_CONTROLLER_CODES = {"conventional": CONVENTIONAL, "bioinspired": BIOINSPIRED}
_MODE_CODES = {"dynamic": DYNAMIC, "kinematic": KINEMATIC}
_INTEGRATOR_CODES = {"rk4": RK4, "euler": EULER}
_ESTIMATOR_CODES = {"oracle": ORACLE}
_DISTURBANCE_CODES = {"none": DIST_NONE, "constant": DIST_CONSTANT, "step": DIST_STEP,
                      "sinusoid": DIST_SINUSOID}


def kernel_inputs(scenario):
    """Translate a validated scenario into the compiled loop's records.

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario

    Returns
    -------
    tuple
        (robot, gains, ref, dist, sim, z0) as taken by :func:`run_loop`.
    """
    rb, ct, ds, sm = scenario.robot, scenario.controller, scenario.disturbance, scenario.sim
    limit = np.inf if rb.torque_limit is None else float(rb.torque_limit)
    robot = Robot(float(rb.mass), float(rb.inertia), float(rb.wheel_radius),
                  float(rb.half_track), limit)
    gains = Gains(_CONTROLLER_CODES[ct.kind], float(ct.c1), float(ct.c2), float(ct.c3),
                  float(ct.c4), float(ct.c5), float(ct.a1), float(ct.b1), float(ct.d1))
    dist = Disturbance(_DISTURBANCE_CODES[ds.kind], float(ds.force), float(ds.moment),
                       float(ds.start), float(ds.frequency))
    sim = Sim(float(sm.dt), int(scenario.n_steps), _MODE_CODES[sm.mode],
              _INTEGRATOR_CODES[sm.integrator], _ESTIMATOR_CODES[scenario.estimator.kind])
    pose, twist = scenario.initial.pose, scenario.initial.twist
    z0 = (float(pose[0]), float(pose[1]), float(wrap_angle(float(pose[2]))),
          float(twist[0]), float(twist[1]), 0.0)
    return robot, gains, reference_from_config(scenario.reference), dist, sim, z0


def simulate(scenario) -> Result:
    """Run one closed-loop simulation.

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario
        A validated scenario (see :func:`neurotrack.load_scenario`).

    Returns
    -------
    Result
        The recorded run, ``n_steps + 1`` rows.

    Raises
    ------
    SimulationError
        If the state becomes non-finite (the loop diverged: gains too high for
        ``sim.dt``, or a torque limit too low to hold the robot).
    """
    robot, gains, ref, dist, sim, z0 = kernel_inputs(scenario)
    log = np.full((sim.n_steps + 1, N_COLUMNS), np.nan)
    rows = run_loop(robot, gains, ref, dist, sim, z0, log)
    if rows < sim.n_steps + 1:
        raise SimulationError(
            f"the simulation diverged (non-finite state) at t = {rows * sim.dt:.6g} s; "
            "try a smaller sim.dt or smaller controller gains")
    return Result(scenario=scenario, data=log)
