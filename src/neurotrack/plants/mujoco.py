"""The MuJoCo plant: a rigid-body differential-drive robot rolling on a floor, stepped
by the compiled loop.

The robot itself — geometry, mass split, MJCF text — is ``neurotrack.plants.mujoco_model``;
this module builds it in MuJoCo (:func:`build_plant`) and reads and advances its state.
The compiled loop steps the physics itself: :func:`mujoco_advance` calls ``mj_step`` by
address (``neurotrack.plants.ffi``), so a MuJoCo run uses the same compiled loop as the
ideal plant.  The ``mujoco`` package is imported only by the functions that build a model,
so the compiled part loads without it.

Frames and signs: the world's z axis is up; the chassis' x axis is its heading and its y
axis points to the left wheel; θ is the yaw of the chassis frame.  Positive wheel torques
drive forward; the right wheel is at y = -l, so τ_R > τ_L turns counter-clockwise, as in
the corrected eq. (29).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from neurotrack.model import disturbance_wrench
from neurotrack.params import PLANT_MUJOCO, TWIST_ODOMETRY, TWIST_SOURCE, Plant
from neurotrack.plants.ffi import call_pp
from neurotrack.plants.mujoco_model import INSTALL, scenario_mjcf

TIP_COSINE = 0.5
"""The robot has tipped over when its chassis' up axis is more than 60° from the vertical
(cosine below this): the loop then stops, as for a non-finite state."""


def _library() -> ctypes.CDLL:
    """The MuJoCo shared library that the ``mujoco`` package loaded."""
    import mujoco  # optional extra (neurotrack[physics]); the kernels load without it

    folder = Path(mujoco.__file__).parent
    found = (
        sorted(folder.glob("libmujoco.so*"))
        + sorted(folder.glob("libmujoco*.dylib"))
        + sorted(folder.glob("mujoco.dll"))
    )
    if not found:
        raise RuntimeError(f"the MuJoCo shared library was not found in {folder}")
    return ctypes.CDLL(str(found[0]))


def step_address() -> int:
    """Address of ``mj_step(const mjModel*, mjData*)`` in the loaded MuJoCo library."""
    return int(ctypes.cast(_library().mj_step, ctypes.c_void_p).value)


def _yaw_quaternion(theta: float) -> np.ndarray:
    return np.array([math.cos(0.5 * theta), 0.0, 0.0, math.sin(0.5 * theta)])


@dataclass(frozen=True, eq=False)
class PhysicsPlant:
    """A built MuJoCo robot, ready for the compiled loop.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        Kept here so that the addresses in ``record`` stay valid.
    record : Plant
        What the compiled loop reads.
    """

    model: object
    data: object
    record: Plant

    def tipped(self) -> bool:
        """Whether the chassis' up axis is more than 60° from the vertical now."""
        return up_cosine(self.data.qpos) < TIP_COSINE

    def unstable(self) -> bool:
        """Whether MuJoCo met a non-finite acceleration (it then resets the state)."""
        import mujoco  # optional extra (neurotrack[physics]); the kernels load without it

        return self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0


def load_model(scenario):
    """Compile the scenario's robot into a ``mujoco.MjModel``.

    Raises
    ------
    ImportError
        Without the ``mujoco`` package, with the command that installs it.
    """
    try:
        import mujoco  # optional extra (neurotrack[physics]); the kernels load without it
    except ImportError as exc:
        raise ImportError(f'plant.kind = "mujoco" needs the MuJoCo package: {INSTALL}') from exc
    return mujoco.MjModel.from_xml_string(scenario_mjcf(scenario))


def rest_height(model) -> tuple[float, np.ndarray]:
    """Height and attitude at which the robot rests: where it is after 1 s at zero
    torque, released at the nominal axle height r.

    Returns
    -------
    tuple
        (z of the chassis frame, m; its quaternion [w, x, y, z] relative to yaw 0).
    """
    import mujoco  # optional extra (neurotrack[physics]); the kernels load without it

    data = mujoco.MjData(model)
    n = math.ceil(1.0 / model.opt.timestep)
    for _ in range(n):
        mujoco.mj_step(model, data)
    return float(data.qpos[2]), data.qpos[3:7].copy()


def place(model, data, pose, twist, height: float, attitude: np.ndarray) -> None:
    """Put the robot at ``pose`` = [x, y, θ] moving at ``twist`` = [v, ω] (rolling).

    The chassis rests at ``height`` with the settled roll and pitch of ``attitude``
    (rotated to θ); the wheels turn at (v ± l ω)/r.
    """
    import mujoco  # optional extra (neurotrack[physics]); the kernels load without it

    r = float(model.geom_size[model.geom("wheel_right").id][0])
    l = float(model.body_pos[model.body("wheel_left").id][1])
    x, y, theta = (float(p) for p in pose)
    v, w = (float(p) for p in twist)
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, _yaw_quaternion(theta), attitude)
    data.qpos[:] = 0.0
    data.qpos[0:3] = (x, y, height)
    data.qpos[3:7] = quat
    data.qvel[:] = 0.0
    data.qvel[0:2] = (v * math.cos(theta), v * math.sin(theta))
    data.qvel[5] = w
    data.qvel[6] = (v + l * w) / r
    data.qvel[7] = (v - l * w) / r
    data.time = 0.0
    mujoco.mj_forward(model, data)


def build_plant(scenario) -> PhysicsPlant:
    """The scenario's MuJoCo robot at its initial state, with the record for the loop.

    The robot first settles at zero torque (:func:`rest_height`), so that the run starts
    from rest on the floor rather than dropping onto it; it is then placed at
    ``initial.pose`` with ``initial.twist``.
    """
    import mujoco  # optional extra (neurotrack[physics]); the kernels load without it

    model = load_model(scenario)
    height, attitude = rest_height(model)
    data = mujoco.MjData(model)
    place(model, data, scenario.initial.pose, scenario.initial.twist, height, attitude)
    record = Plant(
        PLANT_MUJOCO,
        step_address(),
        int(model._address),
        int(data._address),
        int(scenario.plant.substeps),
        TWIST_SOURCE.code(scenario.plant.twist_source),
        int(model.body("chassis").id),
        data.qpos,
        data.qvel,
        data.ctrl,
        data.xfrc_applied,
    )
    return PhysicsPlant(model, data, record)


@njit(cache=True, forceinline=True)
def yaw(qpos):
    """Yaw of the chassis, atan2(2(q_w q_z + q_x q_y), 1 - 2(q_y² + q_z²)), rad in (-π, π]."""
    qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


@njit(cache=True, forceinline=True)
def up_cosine(qpos):
    """Cosine of the angle between the chassis' up axis and the vertical,
    1 - 2(q_x² + q_y²)."""
    return 1.0 - 2.0 * (qpos[4] * qpos[4] + qpos[5] * qpos[5])


@njit(cache=True, forceinline=True)
def chassis_state(qpos, qvel, twist_source, r, l):
    """The plant's truth (x, y, θ, v, ω) read off the MuJoCo state.

    Pose from the chassis frame: its origin (x, y) and its :func:`yaw` θ.  Twist from the
    chassis: v is the origin's velocity along the chassis' x axis R e_x, ω the world-z
    component of its angular velocity R ω_body; or from odometry: v = r (φ̇_R + φ̇_L)/2,
    ω = r (φ̇_R - φ̇_L)/(2 l) (report eq. 29 with rolling without slip).

    Parameters
    ----------
    qpos, qvel : ndarray
        Views of the MuJoCo state (layout in :class:`neurotrack.params.Plant`).
    twist_source : int
        ``TWIST_CHASSIS`` or ``TWIST_ODOMETRY``.
    r, l : float
        Wheel radius and half-track, m.

    Returns
    -------
    tuple of 5 float
        (x m, y m, θ rad in (-π, π], v m/s, ω rad/s).
    """
    theta = yaw(qpos)
    if twist_source == TWIST_ODOMETRY:
        v = 0.5 * r * (qvel[6] + qvel[7])
        w = 0.5 * r * (qvel[6] - qvel[7]) / l
    else:
        qw, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
        ex0 = 1.0 - 2.0 * (qy * qy + qz * qz)
        ex1 = 2.0 * (qx * qy + qw * qz)
        ex2 = 2.0 * (qx * qz - qw * qy)
        v = qvel[0] * ex0 + qvel[1] * ex1 + qvel[2] * ex2
        # Row z of R is (ex2, 2(q_y q_z + q_w q_x), up_cosine); ω = (R ω_body)_z.
        w = ex2 * qvel[3] + 2.0 * (qy * qz + qw * qx) * qvel[4] + up_cosine(qpos) * qvel[5]
    return qpos[0], qpos[1], theta, v, w


# An ordinary call, not inlined into the loop: the MuJoCo plant is the rare case and
# mj_step costs far more than a call, while inlined it made the loop bigger to compile on
# every first run.
@njit(cache=True, forceinline=False)
def mujoco_advance(plant, qpos, qvel, ctrl, xfrc, t, dt, tau_r, tau_l, a_v, a_w, robot, dist):
    """Advance the MuJoCo robot over one control step [t, t + dt).

    The wheel torques are held; the process-noise accelerations a_v, a_w and the
    disturbance τ̄_d of eq. (27) act on the chassis as the world-frame force
    (m a_v - F_d)·[cos θ, sin θ, 0] and torque (I a_w - M_d) about the vertical, updated
    at every physics step (so they accelerate the robot as they do the ideal plant).

    Parameters
    ----------
    plant : Plant
    qpos, qvel, ctrl, xfrc : ndarray
        The record's array views, taken out of it once by the loop.
    t, dt : float
        Step start and length, s.
    tau_r, tau_l : float
        Wheel torques, N·m.
    a_v, a_w : float
        Process-noise accelerations, m/s², rad/s².
    robot : Robot
    dist : Disturbance

    Returns
    -------
    tuple of 5 float
        The truth at t + dt, see :func:`chassis_state`; NaN if the robot has tipped over
        (:data:`TIP_COSINE`).
    """
    ctrl[0] = tau_r
    ctrl[1] = tau_l
    b = plant.body
    h = dt / plant.substeps
    for j in range(plant.substeps):
        theta = yaw(qpos)
        force, moment = disturbance_wrench(dist, t + j * h)
        f = robot.mass * a_v - force
        xfrc[b, 0] = f * math.cos(theta)
        xfrc[b, 1] = f * math.sin(theta)
        xfrc[b, 5] = robot.inertia * a_w - moment
        call_pp(plant.step_fn, plant.model, plant.data)
    if up_cosine(qpos) < TIP_COSINE:
        return math.nan, math.nan, math.nan, math.nan, math.nan
    return chassis_state(qpos, qvel, plant.twist_source, robot.wheel_radius, robot.half_track)
