"""A Gymnasium environment over the compiled closed loop: ``neurotrack/Tracking-v0``.

Importing this module registers the environment::

    import gymnasium
    import neurotrack.gym  # registers neurotrack/Tracking-v0

    env = gymnasium.make("neurotrack/Tracking-v0", scenario="report")

or build it directly: ``neurotrack.gym.TrackingEnv("report")``. Needs the ``gym`` extra
(``pip install 'neurotrack[gym]'``).

The environment runs the SAME compiled loop as :func:`neurotrack.simulate`: the scenario's
robot, plant, sensors, noise streams, estimator and torque law, with the policy in the place
of a Python controller (``neurotrack.control.protocol``). The loop stops at each control
update (every ``controller.rate`` period, or every sim step when the rate is unset), the
action becomes the command there, and the loop runs on to the next update: one
environment step is one control period. The run so far is :meth:`TrackingEnv.result`, a
:class:`neurotrack.Result` whose metrics are those of ``neurotrack run``.

Actions (``action=``), Box spaces of float64; the bounds are the documented range a policy
should sample from, not enforced (a finite action outside them is passed to the loop as
given; a non-finite one is refused):

- ``"twist"`` (default): (v_r, ω_r), m/s, rad/s, in [-max_speed, max_speed] ×
  [-max_turn_rate, max_turn_rate]. The command's rates are 0: the torque law (report eqs.
  55, 56) then only drives the velocity error to 0 at the gains C4, C5.
- ``"command"``: (v_r, ω_r, v̇_r, ω̇_r), the whole protocol command, with the rates in
  [-max_accel, max_accel] m/s² and [-max_angular_accel, max_angular_accel] rad/s²; the
  rates are fed forward by the torque law and ramp the command between updates with
  ``controller.hold = "ramp"``. This is the action of a law (examples/gym_bioinspired.py).
- ``"torques"``: (τ_R, τ_L), N·m, in [-τ_max, τ_max] with τ_max = ``robot.torque_limit`` or
  ``max_torque`` when unset. The loop takes a kinematic command, not torques; the torques
  are given as the command (v̂, ω̂, v̇_r, ω̇_r) whose torque law is exactly them (to
  rounding, v_r = v̂ cancels the velocity-error term). That holds at an update step only,
  so this action needs a control update every sim step (``controller.rate`` unset or
  1/``sim.dt``). The torque limit and the actuator model still apply.

Observation, a float64 Box of 7: (e_D, e_L, e_θ, v̂, ω̂, v_d, ω_d) — the estimated tracking
error in the robot's body frame (report eq. 33, from the estimate the controller reads,
m, m, rad with e_θ in [-π, π)), the estimated twist (m/s, rad/s) and the reference's speed
and turn rate (m/s, rad/s) at the update step. Bounds: e_θ in [-π, π], the rest unbounded.

Reward of a step: ``-(e_D² + e_L² + heading_weight·e_θ²) - effort_weight·effort`` with the
error of the observation the step returns and effort = Σ (τ_R² + τ_L²)·dt over the sim
steps the action drove (the applied torques, N²·m²·s, as the ``control_effort`` metric);
defaults ``heading_weight = 1`` m²/rad², ``effort_weight = 1e-3`` 1/(N²·s). ``info``
holds ``"effort"``, ``"t"`` (s) and, at the end, ``"reason"``.

``terminated`` when the state becomes non-finite (divergence) or, on the MuJoCo plant, the
robot tips over or MuJoCo becomes unstable (``info["reason"]`` is ``"diverged"``,
``"tipped"`` or ``"unstable"``); ``truncated`` when the run reaches ``sim.duration``.
``reset(seed=s)`` sets ``sim.seed = s``: the same seed and the same actions give the same
run, bit for bit. ``reset()`` without a seed uses the scenario's own ``sim.seed`` the first
time and a seed drawn from the environment's generator after that.

``render_mode="rgb_array"``: :meth:`TrackingEnv.render` draws the run so far with the
animation's plan view (``neurotrack.animation``), a 400 × 400 × 3 uint8 image.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

try:
    # gymnasium is the optional "gym" extra; without it this module cannot exist.
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("neurotrack.gym needs gymnasium: pip install 'neurotrack[gym]'") from exc

from neurotrack.animation import _Scene
from neurotrack.control.tracking_error import tracking_error
from neurotrack.errors import InputError, RunError
from neurotrack.layout import COLUMN_INDEX, N_COLUMNS
from neurotrack.loop import initial_state, run_stretch, stretch_arguments
from neurotrack.lowering import kernel_inputs
from neurotrack.params import PLANT, PLANT_MUJOCO, PYTHON
from neurotrack.plants.mujoco import build_plant
from neurotrack.result import Result
from neurotrack.scenario import Scenario, load_scenario
from neurotrack.scenario.schema import SEED_LIMIT
from neurotrack.simulate import revalidate

__all__ = ["ACTIONS", "ENV_ID", "OBSERVATION", "TrackingEnv"]

ENV_ID = "neurotrack/Tracking-v0"
"""The id the environment is registered under."""

ACTIONS = ("twist", "command", "torques")
"""The kinds of action of :class:`TrackingEnv` (see the module's docstring)."""

OBSERVATION = ("e_d", "e_l", "e_theta", "v_hat", "omega_hat", "v_d", "omega_d")
"""The observation's entries, in order."""

_C = COLUMN_INDEX


class TrackingEnv(gymnasium.Env):
    """One scenario's closed loop as a Gymnasium environment (see the module's docstring).

    Parameters
    ----------
    scenario : str, path-like or Scenario
        A preset name, a scenario file, or a :class:`neurotrack.Scenario`; ``sim.mode``
        must be ``"dynamic"``. Its ``controller.kind`` is replaced by the policy.
    action : {"twist", "command", "torques"}
        What an action is.
    render_mode : {None, "rgb_array"}
    heading_weight : float
        w_θ of the reward, m²/rad².
    effort_weight : float
        λ of the reward, 1/(N²·s).
    max_speed, max_turn_rate : float
        Action bounds of v_r (m/s) and ω_r (rad/s).
    max_accel, max_angular_accel : float
        Action bounds of v̇_r (m/s²) and ω̇_r (rad/s²), ``action="command"``.
    max_torque : float
        Action bound of τ_R, τ_L (N·m) with ``action="torques"`` when the robot has no
        ``torque_limit``.

    Raises
    ------
    neurotrack.errors.InputError
        An unknown action or render mode, a kinematic scenario, non-positive bounds, or
        ``action="torques"`` with a control period longer than one sim step.
    neurotrack.scenario.ScenarioError
        The scenario cannot be loaded or is not valid.
    """

    # gymnasium reads the class's metadata; each instance replaces it with its own fps.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        scenario: str | os.PathLike | Scenario = "report",
        *,
        action: str = "twist",
        render_mode: str | None = None,
        heading_weight: float = 1.0,
        effort_weight: float = 1e-3,
        max_speed: float = 2.0,
        max_turn_rate: float = 4.0,
        max_accel: float = 10.0,
        max_angular_accel: float = 20.0,
        max_torque: float = 10.0,
    ) -> None:
        if isinstance(scenario, Scenario):
            scenario = revalidate(scenario, "TrackingEnv")
        else:
            scenario = load_scenario(scenario)
        if scenario.sim.mode != "dynamic":
            raise InputError(
                'TrackingEnv drives the dynamic loop; set sim.mode = "dynamic" '
                f"(got {scenario.sim.mode!r})"
            )
        if action not in ACTIONS:
            raise InputError(f"TrackingEnv: action {action!r} is not one of {', '.join(ACTIONS)}")
        if render_mode not in (None, "rgb_array"):
            raise InputError(
                f"TrackingEnv: render_mode {render_mode!r} is not allowed; use None or 'rgb_array'"
            )
        bounds = {
            "max_speed": max_speed,
            "max_turn_rate": max_turn_rate,
            "max_accel": max_accel,
            "max_angular_accel": max_angular_accel,
            "max_torque": max_torque,
        }
        for name, value in bounds.items():
            if not (math.isfinite(value) and value > 0.0):
                raise InputError(f"TrackingEnv: {name} must be a finite number > 0, got {value!r}")
        self.period = int(scenario.control_period_steps)
        if action == "torques" and self.period != 1:
            raise InputError(
                'TrackingEnv: action="torques" needs a control update every sim step '
                f"(controller.rate unset or 1/sim.dt); this scenario updates every "
                f"{self.period} steps"
            )
        self.scenario = scenario
        self.action = action
        self.render_mode = render_mode
        self.heading_weight = float(heading_weight)
        self.effort_weight = float(effort_weight)
        self.dt = float(scenario.sim.dt)
        self.metadata = {**self.metadata, "render_fps": 1.0 / (self.period * self.dt)}
        robot = scenario.robot
        if action == "twist":
            high = np.array([max_speed, max_turn_rate])
        elif action == "command":
            high = np.array([max_speed, max_turn_rate, max_accel, max_angular_accel])
        else:
            limit = max_torque if robot.torque_limit is None else float(robot.torque_limit)
            high = np.array([limit, limit])
        self._n_action = high.size
        self.action_space = spaces.Box(-high, high, dtype=np.float64)
        obs_high = np.full(len(OBSERVATION), np.inf)
        obs_high[2] = math.pi
        self.observation_space = spaces.Box(-obs_high, obs_high, dtype=np.float64)
        self._seeded_once = False
        self._run: Any = None
        self._done = False

    # -- the run ---------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a run at t = 0 and return the observation at the first update.

        Parameters
        ----------
        seed : int, optional
            The run's ``sim.seed`` (every noise stream of the run derives from it).
        options : dict, optional
            Unused.

        Raises
        ------
        neurotrack.errors.InputError
            A seed that is not an integer in [0, 2⁶²).

        Returns
        -------
        tuple
            (observation, info); info holds ``"t"`` = 0 s and ``"seed"``.
        """
        integer = isinstance(seed, (int, np.integer))
        if seed is not None and not (integer and 0 <= seed < SEED_LIMIT):
            raise InputError(
                f"TrackingEnv.reset: seed must be an integer in [0, 2**62) (sim.seed), got {seed!r}"
            )
        super().reset(seed=seed)
        if seed is not None:
            run_seed = int(seed)
        elif not self._seeded_once:
            run_seed = int(self.scenario.sim.seed)
        else:
            run_seed = int(self.np_random.integers(0, SEED_LIMIT))
        self._seeded_once = True
        scenario = self.scenario.model_copy(
            update={"sim": self.scenario.sim.model_copy(update={"seed": run_seed})}
        )
        physics = build_plant(scenario) if PLANT.code(scenario.plant.kind) == PLANT_MUJOCO else None
        inputs, noise = kernel_inputs(scenario, physics=physics)
        inputs = inputs._replace(gains=inputs.gains._replace(kind=PYTHON))
        log = np.full((inputs.sim.n_steps + 1, N_COLUMNS), np.nan)
        state = initial_state(inputs, noise, 1, np.empty(0))
        stopped, k = run_stretch(inputs, log, state, 0, False, *stretch_arguments(inputs, state))
        # Step 0 is always an update, so the loop stops there before anything can go wrong.
        assert stopped and k == 0
        self._run = _Run(scenario, physics, inputs, log, state, k)
        self._done = False
        return self._observation(), {"t": 0.0, "seed": run_seed}

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` as the command of this control period and run to the next update.

        Returns
        -------
        tuple
            (observation, reward, terminated, truncated, info), see the module's docstring.

        Raises
        ------
        neurotrack.errors.RunError
            Called before :meth:`reset` or after the run ended.
        neurotrack.errors.InputError
            An action of the wrong shape or with a non-finite entry.
        """
        run = self._run
        if run is None or self._done:
            raise RunError("TrackingEnv.step: the run has ended or not started; call reset()")
        values = np.asarray(action, dtype=np.float64).reshape(-1)
        if values.size != self._n_action or not np.all(np.isfinite(values)):
            raise InputError(
                f"TrackingEnv.step: the action must be {self._n_action} finite "
                f"numbers ({self.action}), got {action!r}"
            )
        run.state.command[:] = self._command(values)
        k0 = run.k
        features = stretch_arguments(run.inputs, run.state)
        stopped, k = run_stretch(run.inputs, run.log, run.state, k0, True, *features)
        run.k = k
        # Rows k0 .. k-1 are the steps this action drove (applied torques of the log).
        rows = run.log[k0:k]
        effort = float(np.sum((rows[:, _C["tau_r"]] ** 2 + rows[:, _C["tau_l"]] ** 2) * self.dt))
        info: dict[str, Any] = {"effort": effort}
        terminated = truncated = False
        if not stopped:
            self._done = True
            n_rows = run.log.shape[0]
            physics = run.physics
            if physics is not None and physics.unstable():
                terminated, info["reason"] = True, "unstable"
            elif k < n_rows and physics is not None and physics.tipped():
                terminated, info["reason"] = True, "tipped"
            elif k < n_rows:
                terminated, info["reason"] = True, "diverged"
            else:
                truncated, info["reason"] = True, "duration"
        obs = self._observation()
        info["t"] = float(self._time())
        reward = (
            -(obs[0] * obs[0] + obs[1] * obs[1] + self.heading_weight * obs[2] * obs[2])
            - self.effort_weight * effort
        )
        return obs, float(reward), terminated, truncated, info

    def _command(self, values: np.ndarray) -> np.ndarray:
        """The loop's command (v_r, ω_r, v̇_r, ω̇_r) for an action."""
        if self.action == "twist":
            return np.array([values[0], values[1], 0.0, 0.0])
        if self.action == "command":
            return values
        # The torque law (55, 56) inverted at v_r = v̂, ω_r = ω̂.
        robot = self.scenario.robot
        p = self._run.state.pause
        linear = 0.5 * (values[0] + values[1])
        angular = 0.5 * (values[0] - values[1])
        v_dot = linear / (0.5 * robot.mass * robot.wheel_radius)
        w_dot = angular / (robot.inertia * robot.wheel_radius / (2.0 * robot.half_track))
        return np.array([p[8], p[9], v_dot, w_dot])

    def _time(self) -> float:
        run = self._run
        return (run.k if not self._done else run.k - 1) * self.dt

    def _view(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(estimate x̂, ŷ, θ̂, v̂, ω̂; reference x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d) now."""
        run = self._run
        if not self._done:
            p = run.state.pause
            return tuple(float(v) for v in p[5:10]), tuple(float(v) for v in p[10:17])
        # The run ended: the last row it logged (the last finite one when it diverged).
        row = run.log[run.k - 1]
        est = tuple(
            float(row[_C[c]]) for c in ("x_hat", "y_hat", "theta_hat", "v_hat", "omega_hat")
        )
        ref = tuple(
            float(row[_C[c]]) for c in ("x_ref", "y_ref", "theta_ref", "v_ref", "omega_ref")
        )
        return est, (*ref, math.nan, math.nan)

    def _observation(self) -> np.ndarray:
        est, ref = self._view()
        e_d, e_l, e_th = tracking_error(est[0], est[1], est[2], ref[0], ref[1], ref[2])
        return np.array([e_d, e_l, e_th, est[3], est[4], ref[3], ref[4]], dtype=np.float64)

    @property
    def estimate(self) -> tuple[float, ...]:
        """The estimate the controller reads now: (x̂, ŷ, θ̂, v̂, ω̂), m, m, rad, m/s, rad/s."""
        self._require_run("estimate")
        return self._view()[0]

    @property
    def reference(self) -> tuple[float, ...]:
        """The reference now: (x_d, y_d, θ_d, v_d, ω_d, v̇_d, ω̇_d), report eqs. (35, 36).

        The rates are NaN once the run has ended (the log does not hold them).
        """
        self._require_run("reference")
        return self._view()[1]

    def _require_run(self, what: str) -> None:
        if self._run is None:
            raise RunError(f"TrackingEnv.{what}: call reset() first")

    def result(self) -> Result:
        """The run so far as a :class:`neurotrack.Result` (its rows up to the last step run).

        After the run reached ``sim.duration`` this is the run ``neurotrack.simulate`` would
        record with the same commands; its ``metrics()`` are ``neurotrack run``'s.
        """
        self._require_run("result")
        run = self._run
        return Result(scenario=run.scenario, data=run.log[: run.k])

    # -- rendering -------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """The run so far in the animation's plan view, an (H, W, 3) uint8 image.

        None unless ``render_mode="rgb_array"``. Each call draws a new figure (about 0.2 s
        on the report scenario), so render sparingly in training.
        """
        if self.render_mode != "rgb_array":
            return None
        self._require_run("render")
        run = self._run
        rows = run.log[: run.k]
        if not self._done:
            # The current step's row is logged after its command: draw it from the pause.
            now = np.full((1, N_COLUMNS), np.nan)
            est, ref = self._view()
            z = run.state.z
            now[0, [_C["x"], _C["y"], _C["theta"]]] = z[0], z[1], z[2]
            now[0, [_C["x_hat"], _C["y_hat"], _C["theta_hat"]]] = est[0], est[1], est[2]
            now[0, [_C["x_ref"], _C["y_ref"]]] = ref[0], ref[1]
            now[0, _C["P_xx"]] = run.state.pose_cov[0, 0]
            now[0, _C["P_yy"]] = run.state.pose_cov[1, 1]
            now[0, _C["t"]] = run.k * self.dt
            rows = np.concatenate([rows, now])
        scene = _Scene(Result(scenario=run.scenario, data=rows))
        try:
            scene.update(rows.shape[0] - 1)
            scene.fig.canvas.draw()
            image = np.asarray(scene.fig.canvas.buffer_rgba())[:, :, :3].copy()
        finally:
            scene.fig.clear()
        return image


class _Run:
    """The loop's arguments and state of the current episode."""

    def __init__(self, scenario, physics, inputs, log, state, k):
        self.scenario, self.physics, self.inputs = scenario, physics, inputs
        self.log, self.state, self.k = log, state, k


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="neurotrack.gym:TrackingEnv")
