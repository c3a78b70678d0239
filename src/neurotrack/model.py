"""Robot kinematics and dynamics (report eqs. 25-32, corrected as in docs/theory.md).

The plant state is the 6-tuple ``z = (x, y, θ, v, ω, v_s)``: pose (m, m, rad), twist
(m/s, rad/s) and the controller's neuron state v_s (m/s), which the dynamic plant does not
move (its right-hand side is 0) but which shares the tuple so that one integrator serves
both simulation modes.  Functions take and return tuples of floats rather than arrays:
inside the compiled loop that avoids an allocation per call.
"""

from __future__ import annotations

import math

from numba import njit

from neurotrack.params import DIST_CONSTANT, DIST_SINUSOID, DIST_STEP


@njit(cache=True, forceinline=False)
def unicycle_rates(theta, v, omega):
    """Pose rates of the non-holonomic robot, report eq. (26).

    ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω.

    Parameters
    ----------
    theta : float
        Heading θ, rad.
    v, omega : float
        Linear velocity (m/s) and angular velocity (rad/s).

    Returns
    -------
    tuple of float
        (ẋ, ẏ, θ̇) in m/s, m/s, rad/s.
    """
    return v * math.cos(theta), v * math.sin(theta), omega


@njit(cache=True, forceinline=False)
def body_acceleration(tau_r, tau_l, force, moment, robot):
    """Velocity rates from wheel torques, report eqs. (27)-(32) corrected.

    M̄ V̇ + τ̄_d = B̄ τ with M̄ = diag(m, I) and B̄ = (1/r)[[1, 1], [l, -l]]:

        v̇ = (τ_R + τ_L)/(m r) - F_d/m,    ω̇ = l (τ_R - τ_L)/(I r) - M_d/I.

    The report prints B̄'s second row as [l, l] and M̄⁻¹ = diag(I, m); both are wrong
    (equal torques would then turn the robot).

    Parameters
    ----------
    tau_r, tau_l : float
        Right and left wheel torques, N·m.
    force, moment : float
        Disturbance τ̄_d = [F_d (N), M_d (N·m)].
    robot : Robot
        Physical parameters.

    Returns
    -------
    tuple of float
        (v̇ in m/s², ω̇ in rad/s²).
    """
    m, inertia, r, l = robot.mass, robot.inertia, robot.wheel_radius, robot.half_track
    v_dot = (tau_r + tau_l) / (m * r) - force / m
    omega_dot = l * (tau_r - tau_l) / (inertia * r) - moment / inertia
    return v_dot, omega_dot


@njit(cache=True, forceinline=False)
def disturbance_wrench(dist, t):
    """Generalized disturbance τ̄_d(t) = [F_d, M_d] of report eq. (27).

    none: 0; constant: [F, M]; step: [F, M] for t ≥ start, else 0;
    sinusoid: [F, M]·sin(2π f t).

    Parameters
    ----------
    dist : Disturbance
        Shape and amplitudes.
    t : float
        Time, s.

    Returns
    -------
    tuple of float
        (F_d in N, M_d in N·m).
    """
    if dist.kind == DIST_CONSTANT:
        return dist.force, dist.moment
    if dist.kind == DIST_STEP:
        if t >= dist.start:
            return dist.force, dist.moment
        return 0.0, 0.0
    if dist.kind == DIST_SINUSOID:
        s = math.sin(2.0 * math.pi * dist.frequency * t)
        return dist.force * s, dist.moment * s
    return 0.0, 0.0


@njit(cache=True, forceinline=False)
def saturate_torques(tau_r, tau_l, limit):
    """Clip each wheel torque to [-limit, limit] (N·m); ``limit = inf`` leaves them."""
    return min(max(tau_r, -limit), limit), min(max(tau_l, -limit), limit)


# Inlined into the loop's plant step (``neurotrack.loop.closed_loop_rhs``): a call would copy
# the robot and disturbance records onto the stack at every RK4 stage.
@njit(cache=True, forceinline=True)
def dynamics_rhs(t, z, tau_r, tau_l, robot, dist, a_v, a_w):
    """Right-hand side of the dynamic plant, report eqs. (26) and (28) corrected.

    v̇ and ω̇ carry the step's random process accelerations a_v, a_w on top of (28).

    Parameters
    ----------
    t : float
        Time, s (for the disturbance).
    z : tuple of 6 float
        (x, y, θ, v, ω, v_s); v_s is carried unchanged.
    tau_r, tau_l : float
        Wheel torques held over the step, N·m.
    robot : Robot
    dist : Disturbance
    a_v, a_w : float
        Process-noise accelerations held over the step, m/s², rad/s².

    Returns
    -------
    tuple of 6 float
        ż = (ẋ, ẏ, θ̇, v̇, ω̇, 0).
    """
    xd, yd, thd = unicycle_rates(z[2], z[3], z[4])
    force, moment = disturbance_wrench(dist, t)
    vd, wd = body_acceleration(tau_r, tau_l, force, moment, robot)
    return xd, yd, thd, vd + a_v, wd + a_w, 0.0
