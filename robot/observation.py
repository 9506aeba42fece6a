"""What the robot's sensors give the controller each tick: the `Observation` that a backend (the
simulator, `sim.world.World`; or the hardware) fills in place."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import robot


@dataclass
class Observation:
    """What the controller may read, updated in place every tick (arrays are preallocated)."""

    t_s: float = 0.0  # [s] sim time
    q: np.ndarray = field(default_factory=lambda: np.zeros(robot.N_JOINTS))  # [rad] joint encoders
    qd: np.ndarray = field(default_factory=lambda: np.zeros(robot.N_JOINTS))  # [rad/s]
    tau: np.ndarray = field(default_factory=lambda: np.zeros(robot.N_JOINTS))  # [N m] servo torques
    gyro: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [rad/s] torso IMU, IMU frame
    acc: np.ndarray = field(
        default_factory=lambda: np.zeros(3)
    )  # [m/s^2] specific force, IMU frame
    quat: np.ndarray = field(
        default_factory=lambda: np.array([1.0, 0, 0, 0])
    )  # IMU orientation wxyz
    # ankle F/T [N, N m] in the sensor (foot) frame, rows LEFT/RIGHT, columns fx fy fz tx ty tz:
    # the wrench the leg applies to the foot, about the ankle (standing: fz = -weight above the foot);
    # the ground's push on the sole is its opposite plus the foot's own weight.
    ft: np.ndarray = field(default_factory=lambda: np.zeros((2, 6)))
