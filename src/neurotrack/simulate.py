"""One closed-loop run of a scenario: lower it, run the compiled loop, check the outcome.

The loop itself is ``neurotrack.loop``; the scenario → records translation is
``neurotrack.lowering``. A compiled law's run is one call of the loop; a Python
controller's (``controller.kind = "mpc"`` or ``"python"``) is the loop run in stretches
between its update steps, with the controller asked for its command at each
(:func:`run_controlled`).
"""

from __future__ import annotations

import importlib
import math
import threading
import warnings

import numpy as np

from neurotrack.control.mpc import Mpc
from neurotrack.control.protocol import Controller, Estimate, ReferenceState
from neurotrack.errors import InputError, RunError
from neurotrack.layout import N_COLUMNS
from neurotrack.loop import LoopFeatures, initial_state, run_stretch, stretch_arguments
from neurotrack.lowering import kernel_inputs
from neurotrack.params import PLANT, PLANT_MUJOCO, PYTHON, is_external
from neurotrack.plants.mujoco import build_plant
from neurotrack.result import Result
from neurotrack.scenario import PlantWarning, Scenario, StabilityWarning, validate_scenario


class SimulationError(RunError):
    """The closed loop produced a non-finite state (a diverging run)."""


# catch_warnings swaps the process-wide filter list: two threads re-validating at once could
# restore each other's list and leave the warnings ignored for good.
_QUIET = threading.Lock()


def revalidate(scenario, caller: str) -> Scenario:
    """The scenario validated again, as a file of the same contents would be.

    A :class:`Scenario` is frozen but not sealed: ``model_copy(update=...)`` builds one
    without validation (a negative mass, a string for a number).  Dumping and validating
    it again costs about 50 µs for the presets, against milliseconds to minutes for a
    run.  The warnings of validation (:class:`StabilityWarning`, :class:`PlantWarning`)
    were given when the scenario was first loaded and are not repeated.

    Parameters
    ----------
    scenario : Scenario
    caller : str
        The function asking, for the message (``"simulate"``).

    Returns
    -------
    Scenario
        Equal to ``scenario`` when it is valid.

    Raises
    ------
    neurotrack.errors.InputError
        ``scenario`` is not a :class:`Scenario`.
    neurotrack.scenario.ScenarioError
        It is not valid: the message of :func:`neurotrack.scenario.validate_scenario`,
        one line per key.
    """
    if not isinstance(scenario, Scenario):
        raise InputError(
            f"{caller}: scenario must be a neurotrack.Scenario (from load_scenario), "
            f"got {type(scenario).__name__}"
        )
    # warnings=False: a value of the wrong type is reported by validation, not as
    # pydantic's serialisation warning.
    data = scenario.model_dump(warnings=False)
    with _QUIET, warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        warnings.simplefilter("ignore", PlantWarning)
        return validate_scenario(data, f"{caller}: scenario {scenario.name!r}")


def controller_for(scenario) -> Controller:
    """A fresh Python controller for a scenario of ``controller.kind`` "mpc" or "python".

    ``mpc`` is ``neurotrack.control.mpc.Mpc``; ``python`` builds the class named by
    ``controller.spec`` (``"module:Class"``) with no arguments.

    Raises
    ------
    neurotrack.errors.InputError
        A spec whose module or class cannot be found, or whose class does not follow
        :class:`neurotrack.control.protocol.Controller`.
    """
    kind = scenario.controller.kind
    if kind == "mpc":
        return Mpc()
    spec = scenario.controller.spec
    if spec is None:
        raise InputError(
            'controller.kind = "python" needs controller.spec = "module:Class", or a '
            "controller object passed to neurotrack.simulate(scenario, controller=...)"
        )
    module_name, class_name = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(
            f"controller.spec {spec!r}: cannot import {module_name!r}: {exc}"
        ) from None
    cls = getattr(module, class_name, None)
    if cls is None:
        raise InputError(f"controller.spec {spec!r}: {module_name!r} has no {class_name!r}")
    controller = cls()
    if not isinstance(controller, Controller):
        raise InputError(
            f"controller.spec {spec!r}: {class_name} needs the methods reset(scenario) and "
            "command(t, estimate, reference) (neurotrack.control.protocol.Controller)"
        )
    return controller


def run_controlled(
    scenario, inputs, noise, log, controller: Controller, features: LoopFeatures | None = None
) -> int:
    """Run the loop in stretches, asking ``controller`` for the command at each update.

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario
        Given to ``controller.reset``.
    inputs, noise, log
        As for :func:`neurotrack.loop.run_loop`; ``inputs.gains.kind`` is a Python kind.
    controller : Controller
    features : neurotrack.loop.LoopFeatures, optional
        As for :func:`simulate`.

    Returns
    -------
    int
        Rows written, as :func:`neurotrack.loop.run_loop`.

    Raises
    ------
    SimulationError
        The controller returned something other than four finite numbers.
    """
    controller.reset(scenario)
    state = initial_state(inputs, noise, 1, np.empty(0))
    dt = inputs.sim.dt
    arguments = stretch_arguments(inputs, state, features)
    stopped, k = run_stretch(inputs, log, state, 0, False, *arguments)
    while stopped:
        p = state.pause
        t = k * dt
        command = controller.command(
            t,
            Estimate(float(p[5]), float(p[6]), float(p[7]), float(p[8]), float(p[9])),
            ReferenceState(*(float(v) for v in p[10:17])),
        )
        try:
            values = [float(v) for v in command]
        except (TypeError, ValueError):
            values = []
        if len(values) != 4 or not all(math.isfinite(v) for v in values):
            raise SimulationError(
                f"the controller's command at t = {t:.6g} s is {command!r}; it must be four "
                "finite numbers (v, omega, v_dot, omega_dot)"
            )
        state.command[:] = values
        stopped, k = run_stretch(inputs, log, state, k, True, *arguments)
    return k


def simulate(
    scenario, controller: Controller | None = None, features: LoopFeatures | None = None
) -> Result:
    """Run one closed-loop simulation.

    Parameters
    ----------
    scenario : neurotrack.scenario.Scenario
        A scenario (see :func:`neurotrack.load_scenario`); validated again first
        (:func:`revalidate`), so one changed with ``model_copy`` is checked as a file.
    controller : Controller, optional
        A Python controller to run instead of ``controller.kind``'s law (the scenario's
        ``controller.rate`` and ``hold`` still apply); see ``neurotrack.control.protocol``.
    features : neurotrack.loop.LoopFeatures, optional
        Loop features to compile in besides the scenario's own: code that runs other
        scenarios too passes their union (``neurotrack.batch.loop_features``), so that one
        compiled loop serves all of them.  The result does not depend on it.

    Returns
    -------
    Result
        The recorded run, ``n_steps + 1`` rows.

    Raises
    ------
    neurotrack.scenario.ScenarioError
        If the scenario is not valid (changed after validation).
    SimulationError
        If the state becomes non-finite (the loop diverged: gains too high for
        ``sim.dt``, or a torque limit too low to hold the robot); on the MuJoCo plant also
        if the robot tips over or MuJoCo meets a non-finite acceleration.
    ImportError
        ``plant.kind = "mujoco"`` without the ``mujoco`` package.
    """
    scenario = revalidate(scenario, "simulate")
    physics = None
    if PLANT.code(scenario.plant.kind) == PLANT_MUJOCO:
        physics = build_plant(scenario)
    inputs, noise = kernel_inputs(scenario, physics=physics)
    dt, n_rows = inputs.sim.dt, inputs.sim.n_steps + 1
    # Every row is written, or the run raises: nothing needs filling first.
    log = np.empty((n_rows, N_COLUMNS))
    if controller is not None:
        if scenario.sim.mode != "dynamic":
            raise InputError(
                'a Python controller drives the dynamic loop; set sim.mode = "dynamic" '
                f"(got {scenario.sim.mode!r})"
            )
        inputs = inputs._replace(gains=inputs.gains._replace(kind=PYTHON))
    elif is_external(inputs.gains.kind):
        controller = controller_for(scenario)
    if controller is not None:
        rows = run_controlled(scenario, inputs, noise, log, controller, features)
    else:
        # initial_state and run_stretch from here, not run_loop: each compiled caller level
        # optimises the whole loop's code again, seconds of the first run's compile time.
        state = initial_state(inputs, noise, 1, np.empty(0))
        arguments = stretch_arguments(inputs, state, features)
        _, rows = run_stretch(inputs, log, state, 0, False, *arguments)
    if physics is not None and physics.unstable():
        raise SimulationError(
            "the MuJoCo simulation became unstable (non-finite acceleration); try a larger "
            "plant.substeps, smaller controller gains or a torque limit"
        )
    if rows < n_rows and physics is not None and physics.tipped():
        raise SimulationError(
            f"the MuJoCo robot tipped over (chassis tilted past 60°) at t = "
            f"{rows * dt:.6g} s: the wheel torques lifted it about the axle or the "
            "turn was too fast for its track; try robot.torque_limit, a longer "
            "plant.caster_offset or gentler gains"
        )
    if rows < n_rows:
        raise SimulationError(
            f"the simulation diverged (non-finite state) at t = {rows * dt:.6g} s; "
            "try a smaller sim.dt or smaller controller gains"
        )
    return Result(scenario=scenario, data=log)
