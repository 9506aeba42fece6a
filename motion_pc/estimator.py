"""State estimation from the robot's own sensors (no ground truth): paper §VI-B needs the CoM, its
velocity, the measured ZMP and the capture point.

- Torso orientation: the IMU's orientation estimate (quaternion).
- Torso position and CoM: leg kinematics from the supporting sole(s), whose world poses the gait
  keeps (the Step Data Buffer's foot poses, re-measured at each touchdown). Each sole anchors the
  kinematics at its measured centre of pressure, not at its centre: a sole rolling onto an edge
  turns about that edge, so the CoP point is the part of it that stays where it was put. In double
  support the two anchors are blended by their vertical forces so the estimate does not jump.
- CoM velocity: first-order low-pass filtered derivative of the CoM estimate.
- Measured ZMP: the centre of pressure of each sole from its ankle F/T sensor, combined by vertical
  force (feet under `contact_force_n` are left out).
- Capture point xi = c + c_dot / omega (LIPM, omega = sqrt(g / z_c)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

import robot
from motion_pc import kinematics as kin

_ANKLE_HEIGHT_M = float(robot.ANKLE_HEIGHT_M)
_HALF_SOLE = (0.5 * robot.SOLE_SIZE_M[0], 0.5 * robot.SOLE_SIZE_M[1])


@dataclass(frozen=True)
class EstimatorConfig:
    com_vel_cutoff_hz: float = 25.0  # [Hz] low-pass of the differentiated CoM estimate
    contact_force_n: float = 20.0  # [N] vertical force above which a sole counts in the ZMP
    anchor_filter_s: float = 0.02  # [s] time constant of the anchors' force weights (bouncing feet)


@njit(cache=True, nogil=True)
def quat_to_matrix(q: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z), written into `out` (3, 3)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w * z)
    out[0, 2] = 2 * (x * z + w * y)
    out[1, 0] = 2 * (x * y + w * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w * x)
    out[2, 0] = 2 * (x * z - w * y)
    out[2, 1] = 2 * (y * z + w * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def sole_cop(ft: np.ndarray) -> tuple[float, float, float]:
    """(fz, cop_x, cop_y): ground force [N] and centre of pressure [m] in the sole frame.

    `ft` is the ankle sensor's (fx, fy, fz, tx, ty, tz): the wrench the leg applies to the foot about
    the ankle, foot frame. The ground's wrench is its opposite (the foot's own weight neglected);
    the CoP lies on the sole plane, `ANKLE_HEIGHT_M` below the ankle. cop = 0 when unloaded.
    """
    h = _ANKLE_HEIGHT_M
    fx, fy, fz = -ft[0], -ft[1], -ft[2]
    tx, ty = -ft[3], -ft[4]
    if fz <= 1e-6:
        return fz, 0.0, 0.0
    return fz, (-ty - h * fx) / fz, (tx - h * fy) / fz


@njit(cache=True, nogil=True, error_model="numpy")
def _estimate(
    quat,
    ft,
    anchors,
    anchor_weight,
    R,
    R_sole_t,
    p_sole_t,
    com_t,
    fz_out,
    fxy,
    cop_local,
    p,
    com,
    R_sole,
    p_sole,
    comd,
    prev_com,
    cp,
    zmp,
    pt,
    have_prev,
    alpha,
    dt,
    omega,
    contact_force_n,
):
    """`Estimator.update` past the leg kinematics, compiled (numba: the interpreted scalar code was
    a third of the tick, docs/2026-12-22-compiled-kinematics.md); returns whether the ZMP is valid."""
    quat_to_matrix(quat, R)
    hx, hy = _HALF_SOLE[0], _HALF_SOLE[1]
    for k in range(2):
        fz, cx, cy = sole_cop(ft[k])
        fz_out[k] = fz
        fxy[k, 0] = -ft[k, 0]
        fxy[k, 1] = -ft[k, 1]
        if fz > contact_force_n:
            cx, cy = min(hx, max(-hx, cx)), min(hy, max(-hy, cy))
        else:
            cx = cy = 0.0
        cop_local[k, 0] = cx
        cop_local[k, 1] = cy
    # torso position from the anchoring soles, each at its CoP point
    wsum = anchor_weight[0] + anchor_weight[1]
    p[:] = 0.0
    for k in range(2):
        w = anchor_weight[k] / wsum
        if w > 0.0:
            cx, cy = cop_local[k, 0], cop_local[k, 1]
            a = anchors[k]
            c, s = math.cos(a[3]), math.sin(a[3])
            Rs = R_sole_t[k]
            for j in range(3):  # the CoP point in the torso frame
                pt[j] = p_sole_t[k, j] + Rs[j, 0] * cx + Rs[j, 1] * cy
            pw = R @ pt
            p[0] += w * (a[0] + c * cx - s * cy - pw[0])
            p[1] += w * (a[1] + s * cx + c * cy - pw[1])
            p[2] += w * (a[2] - pw[2])
    com[:] = p + R @ com_t
    for k in range(2):
        R_sole[k] = R @ R_sole_t[k]
        p_sole[k] = p + R @ p_sole_t[k]
    # CoM velocity
    if have_prev:
        for j in range(3):
            comd[j] += alpha * ((com[j] - prev_com[j]) / dt - comd[j])
    prev_com[:] = com
    cp[0] = com[0] + comd[0] / omega
    cp[1] = com[1] + comd[1] / omega
    # measured ZMP
    fz_tot = zx = zy = 0.0
    for k in range(2):
        fz, cx, cy = fz_out[k], cop_local[k, 0], cop_local[k, 1]
        if fz > contact_force_n:
            Rk, pk = R_sole[k], p_sole[k]
            zx += fz * (pk[0] + Rk[0, 0] * cx + Rk[0, 1] * cy)
            zy += fz * (pk[1] + Rk[1, 0] * cx + Rk[1, 1] * cy)
            fz_tot += fz
    valid = fz_tot > 0.0
    if valid:
        zmp[0] = zx / fz_tot
        zmp[1] = zy / fz_tot
    return valid


class Estimator:
    """Per-tick state estimate; every output is a preallocated attribute updated by `update`."""

    def __init__(self, cfg: EstimatorConfig, dt_s: float, com_height_m: float):
        self.cfg = cfg
        self.dt = dt_s
        self.omega = math.sqrt(robot.GRAVITY_MPS2 / com_height_m)
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.com_vel_cutoff_hz * dt_s)
        self.R_torso = np.eye(3)  # torso orientation (IMU)
        self.p_torso = np.zeros(3)  # [m] torso origin, world
        self.com = np.zeros(3)  # [m] CoM, world
        self.comd = np.zeros(3)  # [m/s]
        self.cp = np.zeros(2)  # [m] capture point xy
        self.zmp = np.zeros(2)  # [m] measured ZMP xy, world (last valid one when airborne)
        self.zmp_valid = False
        self.fz = np.zeros(2)  # [N] ground force on each sole (LEFT, RIGHT)
        self.cop_local = np.zeros((2, 2))  # [m] CoP of each sole in its sole frame (clamped to it)
        self.fxy = np.zeros((2, 2))  # [N] ground's horizontal force on each sole, sole frame
        self.R_sole = np.zeros((2, 3, 3))  # measured sole orientations, world
        self.p_sole = np.zeros((2, 3))  # [m] measured sole positions, world
        self.R_sole_t = np.zeros((2, 3, 3))  # sole orientation in the torso frame (FK)
        self.p_sole_t = np.zeros((2, 3))  # [m] sole position in the torso frame (FK)
        self.com_t = np.zeros(3)  # [m] CoM in the torso frame
        self._prev_com = np.zeros(3)
        self._pt = np.zeros(3)
        self._w_alpha = 1.0 - math.exp(-dt_s / cfg.anchor_filter_s)
        self._w_filt = np.full(2, 0.5 * robot.TOTAL_MASS_KG * robot.GRAVITY_MPS2)
        self._have_prev = False

    def reset(self) -> None:
        self._have_prev = False
        self.comd[:] = 0.0
        self._w_filt[:] = 0.5 * robot.TOTAL_MASS_KG * robot.GRAVITY_MPS2

    def update(
        self,
        q: np.ndarray,
        quat: np.ndarray,
        ft: np.ndarray,
        anchors: np.ndarray,
        anchor_weight: np.ndarray,
    ) -> None:
        """One tick: joint angles `q` (12), IMU quaternion, F/T (2, 6), the supporting soles' world
        poses `anchors` (2, 4: x, y, z, yaw, flat on the ground) and their anchoring weights (2,)
        (0 for a swinging foot; see `anchor_weights`)."""
        for k, side in enumerate(robot.SIDES):
            kin.leg_fk(side, q[6 * k : 6 * k + 6], self.R_sole_t[k], self.p_sole_t[k])
        kin.com_in_torso(q, self.com_t)
        self.zmp_valid = bool(
            _estimate(
                quat,
                ft,
                anchors,
                anchor_weight,
                self.R_torso,
                self.R_sole_t,
                self.p_sole_t,
                self.com_t,
                self.fz,
                self.fxy,
                self.cop_local,
                self.p_torso,
                self.com,
                self.R_sole,
                self.p_sole,
                self.comd,
                self._prev_com,
                self.cp,
                self.zmp,
                self._pt,
                self._have_prev,
                self._alpha,
                self.dt,
                self.omega,
                self.cfg.contact_force_n,
            )
        )
        self._have_prev = True

    def anchor_weights(self, in_contact: tuple[bool, bool], out: np.ndarray) -> np.ndarray:
        """Anchoring weights for `update` from the gait's contact flags and the last forces.

        A foot the gait says is in contact anchors with its vertical force, low-pass filtered so a
        bouncing foot does not make the estimate jump; a foot not in contact does not anchor. With
        a single foot in contact that foot alone anchors.
        """
        a = self._w_alpha
        w = self._w_filt
        for k in range(2):
            if in_contact[k]:
                w[k] += a * (max(self.fz[k], 0.0) - w[k])
            else:
                w[k] = 0.0
        n = int(in_contact[0]) + int(in_contact[1])
        if n == 1:
            out[0], out[1] = float(in_contact[0]), float(in_contact[1])
        elif w[0] + w[1] > 1e-6:
            out[:] = w
        else:
            out[:] = 1.0
        return out
