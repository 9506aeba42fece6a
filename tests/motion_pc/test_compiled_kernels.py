"""The motion tick's compiled kernels (numba) against their own source run by CPython (`py_func`),
bit for bit: compiling them must not change a single run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import robot
from motion_pc import estimator, kinematics, preview
from motion_pc.controller import warm_up
from motion_pc.preview import PreviewController
from motion_pc.zmp_reference import _fill_rows


def _both(kernel, args: tuple):
    """Run `kernel` compiled and interpreted on copies of `args`; both results and both sets of
    (written) arguments."""
    a, b = (tuple(x.copy() if isinstance(x, np.ndarray) else x for x in args) for _ in range(2))
    return (kernel(*a), a), (kernel.py_func(*b), b)


def _equal(x, y) -> bool:
    if isinstance(x, np.ndarray):
        return np.array_equal(x, y, equal_nan=True)
    if isinstance(x, tuple | list):
        return len(x) == len(y) and all(_equal(u, v) for u, v in zip(x, y, strict=True))
    return x == y or (x != x and y != y)


@pytest.mark.parametrize("side", robot.SIDES)
def test_leg_kinematics_compiled_equal_interpreted(side):
    rng = np.random.default_rng(1)
    hip, lim = kinematics._HIP_ARRAY[side], kinematics._LIMITS[side]
    for _ in range(300):
        q = rng.uniform(-0.9, 0.9, 6)
        R = Rotation.from_euler("xyz", rng.uniform(-0.4, 0.4, 3)).as_matrix()
        p = np.array([0.0, 0.1, -0.7]) + rng.normal(0.0, 0.08, 3)
        for kernel, make in (
            (kinematics._leg_fk_kernel, (hip, q, np.zeros((3, 3)), np.zeros(3))),
            (kinematics._leg_ik_kernel, (hip, lim, R, p, np.zeros(6))),
            (kinematics._knee_ankle_kernel, (hip, q)),
            (kinematics._leg_moment_kernel, (hip, q)),
        ):
            (r1, a1), (r2, a2) = _both(kernel, make)
            assert _equal(r1, r2) and _equal(a1, a2), kernel


def test_com_and_sole_frame_compiled_equal_interpreted():
    rng = np.random.default_rng(2)
    hl, hr = kinematics._HIP_ARRAY["left"], kinematics._HIP_ARRAY["right"]
    for i in range(300):
        q12 = rng.uniform(-0.9, 0.9, 12)
        Rt, Rs = (Rotation.random(random_state=i + k).as_matrix() for k in (0, 1000))
        pt, ps = rng.normal(size=3), rng.normal(size=3)
        (r1, a1), (r2, a2) = _both(kinematics._com_kernel, (hl, hr, q12, np.zeros(3)))
        assert _equal(a1, a2)
        (r1, a1), (r2, a2) = _both(
            kinematics._sole_in_torso_kernel,
            (Rt, pt, Rs, ps, np.zeros((3, 3)), np.zeros(3)),
        )
        assert _equal(a1, a2)


def test_estimate_compiled_equal_interpreted():
    rng = np.random.default_rng(3)
    for i in range(300):
        quat = Rotation.random(random_state=i).as_quat(scalar_first=True)
        ft = rng.normal(0.0, 30.0, (2, 6))
        ft[:, 2] = -rng.uniform(0.0, 300.0, 2)  # the leg pushes down
        if i % 5 == 0:
            ft[i % 2, 2] = 0.0  # an unloaded sole
        anchors = rng.normal(0.0, 0.3, (2, 4))
        w = rng.uniform(0.0, 1.0, 2)
        if i % 3 == 0:
            w[i % 2] = 0.0  # a swinging foot does not anchor
        R_sole_t = np.stack([Rotation.random(random_state=7 * i + k).as_matrix() for k in (1, 2)])
        p_sole_t, com_t = rng.normal(0.0, 0.5, (2, 3)), rng.normal(0.0, 0.1, 3)
        prev = rng.normal(size=3)

        args = (
            quat, ft, anchors, w, np.zeros((3, 3)), R_sole_t, p_sole_t, com_t, np.zeros(2),
            np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(3), np.zeros(3), np.zeros((2, 3, 3)),
            np.zeros((2, 3)), np.full(3, 0.1), prev, np.zeros(2), np.zeros(2), np.zeros(3),
            bool(i % 2), 0.27, 0.002, 3.5, 20.0,
        )  # fmt: skip
        (r1, a1), (r2, a2) = _both(estimator._estimate, args)
        assert r1 == r2 and _equal(a1, a2)


def test_preview_step_compiled_equal_interpreted():
    rng = np.random.default_rng(4)
    p = PreviewController()
    p.reset((0.01, -0.02))
    for _ in range(200):
        ref = rng.normal(0.0, 0.1, (p.n, 2))

        args = (
            ref, p._x, p._xp, p._dx, p._xn, p._bu, p._e, p._u, p._du, p._tmp, p.zmp,
            p._gd_diff, p._gx, p._gi, p._a, p._b_col, p._c,
        )  # fmt: skip
        (_, a1), (_, a2) = _both(preview._step, args)
        assert _equal(a1, a2)
        p.step(ref)  # walk the state on


def test_quaternion_and_centre_of_pressure_compiled_equal_interpreted():
    rng = np.random.default_rng(5)
    for i in range(300):
        q = Rotation.random(random_state=i).as_quat(scalar_first=True)
        a, b = np.zeros((3, 3)), np.zeros((3, 3))
        estimator.quat_to_matrix(q, a)
        estimator.quat_to_matrix.py_func(q, b)
        assert np.array_equal(a, b)
        ft = rng.normal(0.0, 30.0, 6)
        ft[2] = -abs(ft[2]) if i % 4 else 0.0
        assert estimator.sole_cop(ft) == estimator.sole_cop.py_func(ft)


def test_whole_body_ik_compiled_equal_interpreted():
    rng = np.random.default_rng(6)
    for i in range(300):
        feet = np.array([[0.0, 0.1, 0.0, 0.0], [0.0, -0.1, 0.0, 0.0]]) + rng.normal(0, 0.05, (2, 4))
        feet[:, 3] += rng.uniform(-3.2, 3.2)  # both yaws past +-pi now and then
        ankle_dq = rng.normal(0.0, 0.03, (2, 2))
        weight = rng.uniform(0.0, 1.0, 2) * (i % 3 != 0)
        R_est = Rotation.from_euler("xyz", rng.normal(0.0, 0.05, 3)).as_matrix()
        p_est = np.array([0.0, 0.0, 0.75]) + rng.normal(0.0, 0.02, 3)
        com = tuple(np.array([0.0, 0.0, 0.78]) + rng.normal(0.0, 0.03, 3))
        args = (
            feet, ankle_dq, weight, R_est, p_est, *com, kinematics._HIPS, kinematics._LIMS,
            np.zeros((3, 3)), np.zeros(3), np.zeros(3), rng.normal(0.0, 0.02, 3), np.zeros(12),
            np.zeros((3, 3, 3)), np.zeros((3, 3)),
        )  # fmt: skip
        (_, a1), (_, a2) = _both(kinematics._whole_body_kernel, args)
        assert _equal(a1, a2)


def test_warm_up_compiles_every_kernel_of_the_tick():
    assert warm_up() >= 0.0
    kernels = (
        kinematics._whole_body_kernel,
        kinematics._leg_fk_kernel,
        kinematics._com_kernel,
        estimator._estimate,
        preview._step,
        _fill_rows,
    )
    assert all(k.signatures for k in kernels)
