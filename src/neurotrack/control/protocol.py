"""The protocol of a controller written in Python.

A Python controller is any object with the two methods of :class:`Controller`. The compiled
loop runs the plant, the sensors and the filters between two control updates, stops at each
update step k (k % P == 0, P the control period in steps), and the caller asks the
controller for its command at t_k = k·dt from what the controller is allowed to see: the
estimate (the true state with the oracle estimator) and the reference. The command goes
through the same torque law (report eqs. 55, 56), torque limit and actuator model as the
compiled laws' commands, and is held between updates as ``controller.hold`` says.

Units: m, rad, s throughout; angles in rad, θ wrapped to [-π, π).

A controller must be deterministic given the scenario and the sequence of calls (the same
seed gives the same run, bit for bit), must return finite numbers, and may keep any state
it likes between calls; :meth:`Controller.reset` is called once per run, before t = 0.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable


class Estimate(NamedTuple):
    """What the controller sees of the robot at t_k.

    Attributes
    ----------
    x, y : float
        Estimated position, m.
    theta : float
        Estimated heading, rad, in [-π, π).
    v, omega : float
        Estimated linear and angular velocity, m/s, rad/s.
    """

    x: float
    y: float
    theta: float
    v: float
    omega: float


class ReferenceState(NamedTuple):
    """The reference at t_k (report eqs. 35, 36).

    Attributes
    ----------
    x, y, theta : float
        Reference pose, m, m, rad.
    v, omega : float
        Reference twist v_d, ω_d, m/s, rad/s.
    v_dot, omega_dot : float
        Its rates v̇_d, ω̇_d, m/s², rad/s².
    """

    x: float
    y: float
    theta: float
    v: float
    omega: float
    v_dot: float
    omega_dot: float


class Command(NamedTuple):
    """A kinematic command and its rates, the input of the torque law (55, 56).

    Attributes
    ----------
    v, omega : float
        v_r, ω_r: commanded linear and angular velocity, m/s, rad/s.
    v_dot, omega_dot : float
        v̇_r, ω̇_r: their time derivatives, m/s², rad/s². The torque law feeds them forward;
        with ``controller.hold = "ramp"`` the command moves on at these rates until the next
        update. A controller without analytic rates may return a filtered difference.
    """

    v: float
    omega: float
    v_dot: float
    omega_dot: float


@runtime_checkable
class Controller(Protocol):
    """A tracking controller the loop can call: ``reset`` once, then ``command`` per update."""

    def reset(self, scenario: Any) -> None:
        """Prepare for a run of ``scenario`` (a ``neurotrack.scenario.Scenario``), before t = 0."""

    def command(self, t: float, estimate: Estimate, reference: ReferenceState) -> Command:
        """The command at time ``t`` (s), from the estimate and the reference at ``t``."""
        ...
