"""Leg kinematics of the biped (robot/__init__.py): analytic IK, FK and the whole-body CoM model.

Pure functions of joint angles and poses in the torso frame (x forward, y left, z up). Joint order
per leg: hip yaw (z), hip roll (x), hip pitch (y), knee (y), ankle pitch (y), ankle roll (x); the hip
axes intersect at the hip point and the ankle axes at the ankle point, so the 6-DoF leg has the
closed-form inverse of Kajita et al., *Introduction to Humanoid Robotics* §2.5 (IK_leg).

They run twice per 2 ms tick, so their bodies are compiled (numba, `cache=True`; 3-7x faster than
the interpreted source, docs/2026-12-22-compiled-kinematics.md). Each `_kernel.py_func` is the
same source run by CPython, and the tests hold the two bit-equal. The kernels live in this one file:
numba's on-disk cache notices edits of a kernel's own file only.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

import robot

A = float(robot.THIGH_LENGTH_M)
B = float(robot.SHANK_LENGTH_M)
H = float(robot.ANKLE_HEIGHT_M)
MAX_REACH_M = A + B  # hip -> ankle when the knee is straight
_LIMITS = {s: np.array(robot.JOINT_LIMITS[s], dtype=float) for s in robot.SIDES}
_HIP = {s: robot.HIP_OFFSET_M[s] for s in robot.SIDES}
_HIP_ARRAY = {s: np.array(robot.HIP_OFFSET_M[s], dtype=float) for s in robot.SIDES}
# the links' masses and CoM offsets (_leg_moment), as plain floats the compiled code folds in
_D_THIGH = float(-robot.THIGH_COM_M[2])
_D_SHANK = float(-robot.SHANK_COM_M[2])
_D_FOOT = float(robot.FOOT_COM_M[2])
_M_HIP = float(robot.HIP_LINKS_MASS_KG)
_M_THIGH = float(robot.THIGH_MASS_KG)
_M_SHANK = float(robot.SHANK_MASS_KG)
_M_ANKLE = float(robot.ANKLE_LINK_MASS_KG)
_M_FOOT = float(robot.FOOT_MASS_KG)
_M_TORSO = float(robot.TORSO_MASS_KG)
_TORSO_COM = tuple(float(v) for v in robot.TORSO_COM_M)
_INV_MASS = 1.0 / robot.TOTAL_MASS_KG

_jit = njit(cache=True, nogil=True)


@_jit
def _leg_ik_kernel(hip, lim, R_sole, p_sole, q):
    """IK_leg into `q` (6,); returns `exact` (see `leg_ik`)."""
    hx, hy, hz = hip[0], hip[1], hip[2]
    # ankle = sole + R_sole (0, 0, H)
    ax = p_sole[0] + R_sole[0, 2] * H
    ay = p_sole[1] + R_sole[1, 2] * H
    az = p_sole[2] + R_sole[2, 2] * H
    dx, dy, dz = hx - ax, hy - ay, hz - az
    # r = R_sole^T (hip - ankle): the hip seen from the ankle, in the foot frame
    rx = R_sole[0, 0] * dx + R_sole[1, 0] * dy + R_sole[2, 0] * dz
    ry = R_sole[0, 1] * dx + R_sole[1, 1] * dy + R_sole[2, 1] * dz
    rz = R_sole[0, 2] * dx + R_sole[1, 2] * dy + R_sole[2, 2] * dz
    C = math.sqrt(rx * rx + ry * ry + rz * rz)
    exact = True
    c5 = (C * C - A * A - B * B) / (2.0 * A * B)
    if c5 >= 1.0:
        knee, exact = 0.0, False
    elif c5 <= -1.0:
        knee, exact = math.pi, False
    else:
        knee = math.acos(c5)
    q6a = math.asin(min(1.0, (A / C) * math.sin(math.pi - knee)))
    roll = math.atan2(ry, rz)
    if roll > math.pi / 2:
        roll -= math.pi
    elif roll < -math.pi / 2:
        roll += math.pi
    pitch = -math.atan2(rx, math.copysign(math.sqrt(ry * ry + rz * rz), rz)) - q6a
    # R_hip = R_sole Rx(-roll) Ry(-(pitch + knee)) = Rz(yaw) Rx(hip roll) Ry(hip pitch)
    ca, sa = math.cos(-roll), math.sin(-roll)
    b = -(pitch + knee)
    cb, sb = math.cos(b), math.sin(b)
    # M = Rx(a) Ry(b); only the columns needed below
    m00, m01, m02 = cb, 0.0, sb
    m10, m11, m12 = sa * sb, ca, -sa * cb
    m20, m21, m22 = -ca * sb, sa, ca * cb
    F = R_sole
    r01 = F[0, 0] * m01 + F[0, 1] * m11 + F[0, 2] * m21
    r11 = F[1, 0] * m01 + F[1, 1] * m11 + F[1, 2] * m21
    r21 = F[2, 0] * m01 + F[2, 1] * m11 + F[2, 2] * m21
    r20 = F[2, 0] * m00 + F[2, 1] * m10 + F[2, 2] * m20
    r22 = F[2, 0] * m02 + F[2, 1] * m12 + F[2, 2] * m22
    yaw = math.atan2(-r01, r11)
    cz, sz = math.cos(yaw), math.sin(yaw)
    hip_roll = math.atan2(r21, -r01 * sz + r11 * cz)
    hip_pitch = math.atan2(-r20, r22)
    q[0], q[1], q[2], q[3], q[4], q[5] = yaw, hip_roll, hip_pitch, knee, pitch, roll
    for i in range(6):
        lo, hi = lim[i, 0], lim[i, 1]
        if q[i] < lo:
            q[i], exact = lo, False
        elif q[i] > hi:
            q[i], exact = hi, False
    return exact


def leg_ik(
    side: str, R_sole: np.ndarray, p_sole: np.ndarray, out: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """Joint angles placing the `side` sole at pose (R_sole, p_sole) in the torso frame.

    Returns (q (6,), exact): `exact` is False when the ankle was out of reach (the knee is then
    straight and the leg points at the target) or a joint hit its limit (the angle is clamped).
    """
    q = np.empty(6) if out is None else out
    exact = _leg_ik_kernel(
        _HIP_ARRAY[side], _LIMITS[side], _f64(R_sole, (3, 3)), _f64(p_sole, (3,)), q
    )
    return q, bool(exact)


@_jit
def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@_jit
def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@_jit
def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@_jit
def _knee_ankle_kernel(hip, q):
    """(kx, ky, kz, ax, ay, az): knee and ankle centres in the torso frame."""
    hx, hy, hz = hip[0], hip[1], hip[2]
    cz, sz = math.cos(q[0]), math.sin(q[0])
    cx, sx = math.cos(q[1]), math.sin(q[1])
    t = q[2]
    s, c = math.sin(t), math.cos(t)
    kx = hx + A * (-cz * s - sz * sx * c)
    ky = hy + A * (-sz * s + cz * sx * c)
    kz = hz + A * (-cx * c)
    t = q[2] + q[3]
    s, c = math.sin(t), math.cos(t)
    ax = kx + B * (-cz * s - sz * sx * c)
    ay = ky + B * (-sz * s + cz * sx * c)
    az = kz + B * (-cx * c)
    return kx, ky, kz, ax, ay, az


@_jit
def _leg_fk_kernel(hip, q, R_out, p_out):
    R = _rot_z(q[0]) @ _rot_x(q[1]) @ _rot_y(q[2] + q[3] + q[4]) @ _rot_x(q[5])
    _, _, _, ax, ay, az = _knee_ankle_kernel(hip, q)
    p_out[0] = ax - R[0, 2] * H
    p_out[1] = ay - R[1, 2] * H
    p_out[2] = az - R[2, 2] * H
    R_out[:, :] = R


def leg_fk(
    side: str, q: np.ndarray, R_out: np.ndarray | None = None, p_out: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sole pose (R_sole (3, 3), p_sole (3,)) in the torso frame for the leg's 6 joint angles
    (written into `R_out`, `p_out` when given)."""
    R = np.empty((3, 3)) if R_out is None else R_out
    p = np.empty(3) if p_out is None else p_out
    _leg_fk_kernel(_HIP_ARRAY[side], _f64(q, (6,)), R, p)
    return R, p


def _f64(a, shape: tuple[int, ...]) -> np.ndarray:
    """`a` as a contiguous float64 array of `shape` (no copy when it already is one)."""
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape != shape:
        raise ValueError(f"expected shape {shape}, got {a.shape}")
    return a


def leg_points(side: str, q: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    """The leg's hip, knee and ankle centres in the torso frame for its 6 joint angles (the
    links the log draws)."""
    kx, ky, kz, ax, ay, az = _knee_ankle_kernel(_HIP_ARRAY[side], _f64(q, (6,)))
    return tuple(float(v) for v in _HIP[side]), (kx, ky, kz), (ax, ay, az)


@_jit
def _leg_moment_kernel(hip, q):
    """Sum of m_i * c_i over one leg's links, in the torso frame [kg m]."""
    hx, hy, hz = hip[0], hip[1], hip[2]
    cz, sz = math.cos(q[0]), math.sin(q[0])
    cx, sx = math.cos(q[1]), math.sin(q[1])
    t = q[2]
    s, c = math.sin(t), math.cos(t)
    ux, uy, uz = -cz * s - sz * sx * c, -sz * s + cz * sx * c, -cx * c  # thigh axis (down)
    t = q[2] + q[3]
    s, c = math.sin(t), math.cos(t)
    vx, vy, vz = -cz * s - sz * sx * c, -sz * s + cz * sx * c, -cx * c  # shank axis (down)
    kx, ky, kz = hx + A * ux, hy + A * uy, hz + A * uz
    ax, ay, az = kx + B * vx, ky + B * vy, kz + B * vz
    # foot's own down axis: R_foot[:, 2] scaled by -1 (foot CoM is below the ankle)
    t = q[2] + q[3] + q[4]
    s, c = math.sin(t), math.cos(t)
    cr, sr = math.cos(q[5]), math.sin(q[5])
    # R_foot[:, 2] = Rz Rx Ry(t) Rx(r) e_z = Rz Rx (s cr, -sr, c cr)
    fx0, fy0, fz0 = s * cr, -sr, c * cr
    wy, wz = cx * fy0 - sx * fz0, sx * fy0 + cx * fz0
    wx, wy = cz * fx0 - sz * wy, sz * fx0 + cz * wy
    dt_, ds_, df_ = _D_THIGH, _D_SHANK, _D_FOOT
    mh, mt, ms = _M_HIP, _M_THIGH, _M_SHANK
    ma, mf = _M_ANKLE, _M_FOOT
    mx = mh * hx + mt * (hx + dt_ * ux) + ms * (kx + ds_ * vx) + (ma + mf) * ax + mf * df_ * wx
    my = mh * hy + mt * (hy + dt_ * uy) + ms * (ky + ds_ * vy) + (ma + mf) * ay + mf * df_ * wy
    mz = mh * hz + mt * (hz + dt_ * uz) + ms * (kz + ds_ * vz) + (ma + mf) * az + mf * df_ * wz
    return mx, my, mz


@_jit
def _com_kernel(hip_left, hip_right, q12, c):
    lx, ly, lz = _leg_moment_kernel(hip_left, q12[0:6])
    rx, ry, rz = _leg_moment_kernel(hip_right, q12[6:12])
    mt = _M_TORSO
    tx, ty, tz = _TORSO_COM
    inv = _INV_MASS
    c[0] = (mt * tx + lx + rx) * inv
    c[1] = (mt * ty + ly + ry) * inv
    c[2] = (mt * tz + lz + rz) * inv


def com_in_torso(q12: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Whole-body centre of mass in the torso frame for the 12 joint angles (left leg first)."""
    c = np.empty(3) if out is None else out
    _com_kernel(_HIP_ARRAY["left"], _HIP_ARRAY["right"], _f64(q12, (12,)), c)
    return c


@_jit
def _sole_in_torso_kernel(R_torso, p_torso, R_sole, p_sole, R_out, p_out):
    Rt = R_torso.T
    R_out[:, :] = Rt @ R_sole
    p_out[:] = Rt @ (p_sole - p_torso)


def sole_in_torso(
    R_torso: np.ndarray,
    p_torso: np.ndarray,
    R_sole: np.ndarray,
    p_sole: np.ndarray,
    R_out: np.ndarray | None = None,
    p_out: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A world-frame sole pose expressed in the torso frame (written into `R_out`, `p_out` when
    given)."""
    R = np.empty((3, 3)) if R_out is None else R_out
    p = np.empty(3) if p_out is None else p_out
    m3, v3 = (3, 3), (3,)
    _sole_in_torso_kernel(
        _f64(R_torso, m3), _f64(p_torso, v3), _f64(R_sole, m3), _f64(p_sole, v3), R, p
    )
    return R, p


@_jit
def _yaw_matrix(yaw, out):
    c, s = math.cos(yaw), math.sin(yaw)
    out[0, 0], out[0, 1], out[0, 2] = c, -s, 0.0
    out[1, 0], out[1, 1], out[1, 2] = s, c, 0.0
    out[2, 0], out[2, 1], out[2, 2] = 0.0, 0.0, 1.0


@_jit
def _tilted_sole(yaw, pitch, roll, out):
    """R = Rz(yaw) Ry(pitch) Rx(roll), written into `out`."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(pitch), math.sin(pitch)
    cx, sx = math.cos(roll), math.sin(roll)
    out[0, 0], out[0, 1], out[0, 2] = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
    out[1, 0], out[1, 1], out[1, 2] = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
    out[2, 0], out[2, 1], out[2, 2] = -sy, cy * sx, cy * cx


@_jit
def _whole_body_kernel(
    feet,
    ankle_dq,
    frame_weight,
    R_est,
    p_est,
    cx,
    cy,
    cz,
    hips,
    lims,
    Rt,
    pt,
    com_ref,
    com_t,
    q,
    work_m,
    work_v,
):
    """`whole_body_ik` (see there); `work_m` (3, 3, 3), `work_v` (3, 3) its scratch."""
    yl, yr = feet[0, 3], feet[1, 3]
    yaw = yr + 0.5 * ((yl - yr + math.pi) % (2.0 * math.pi) - math.pi)
    _yaw_matrix(yaw, Rt)
    com_ref[0], com_ref[1], com_ref[2] = cx, cy, cz
    pt[0] = cx - (Rt[0, 0] * com_t[0] + Rt[0, 1] * com_t[1])
    pt[1] = cy - (Rt[1, 0] * com_t[0] + Rt[1, 1] * com_t[1])
    pt[2] = cz - com_t[2]
    Rw, R_s, Rb = work_m[0], work_m[1], work_m[2]
    p, p_s, pb = work_v[0], work_v[1], work_v[2]
    for k in range(2):
        f = feet[k]
        # the ankle damping offsets tilt the commanded sole about the ankle (torso held): on a
        # sole flat on the ground this becomes ankle torque, not a lean of the whole body
        _tilted_sole(f[3], ankle_dq[k, 0], ankle_dq[k, 1], Rw)
        p[0] = f[0] + Rw[0, 2] * -H
        p[1] = f[1] + Rw[1, 2] * -H
        p[2] = f[2] + H + Rw[2, 2] * -H
        a = frame_weight[k]
        if a > 0.0:  # the torso frame blended toward the estimate's (a landing foot's own frame)
            b = 1.0 - a
            for i in range(3):
                pb[i] = p_est[i] * a + pt[i] * b
                for j in range(3):
                    Rb[i, j] = R_est[i, j] * a + Rt[i, j] * b
            _sole_in_torso_kernel(Rb, pb, Rw, p, R_s, p_s)
        else:
            _sole_in_torso_kernel(Rt, pt, Rw, p, R_s, p_s)
        _leg_ik_kernel(hips[k], lims[k], R_s, p_s, q[6 * k : 6 * k + 6])
    _com_kernel(hips[0], hips[1], q, com_t)


_HIPS = np.stack([_HIP_ARRAY[s] for s in robot.SIDES])
_LIMS = np.stack([_LIMITS[s] for s in robot.SIDES])


def whole_body_ik(
    feet: np.ndarray,
    ankle_dq: np.ndarray,
    frame_weight: np.ndarray,
    R_est: np.ndarray,
    p_est: np.ndarray,
    com_xyz: tuple[float, float, float],
    R_torso: np.ndarray,
    p_torso: np.ndarray,
    com_ref: np.ndarray,
    com_t: np.ndarray,
    q: np.ndarray,
    work: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """The torso pose that puts the model CoM at `com_xyz` (world), then both legs' IK into `q`
    (12,), in place.

    The torso's yaw is halfway between the feet's (`feet` (2, 4): x, y, z, yaw), its origin from
    `com_t`, the CoM in the torso frame of the last posture commanded, which is then updated to
    the new one. Each sole is tilted about its ankle by `ankle_dq` (2, 2: pitch, roll offsets of
    the ankle damping) and put in a torso frame blended toward the estimated one (`R_est`,
    `p_est`) by `frame_weight` (2,). Writes `R_torso`, `p_torso`, `com_ref` (= `com_xyz`),
    `com_t` and `q`. `work`: scratch arrays (3, 3, 3) and (3, 3), made here when not given.
    """
    cx, cy, cz = com_xyz
    wm, wv = work if work is not None else (np.empty((3, 3, 3)), np.empty((3, 3)))
    _whole_body_kernel(
        feet, ankle_dq, frame_weight, R_est, p_est, float(cx), float(cy), float(cz),
        _HIPS, _LIMS, R_torso, p_torso, com_ref, com_t, q, wm, wv,
    )  # fmt: skip
