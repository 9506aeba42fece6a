"""Posture stabilisation (paper §VI-B): vibration damping and contact force control.

(a) Vibration damping (§VI-B1). The position-controlled robot is a compliant LIPM: the commanded
    CoM u and the actual CoM c are joined by the joints', structure's and soles' stiffness, so
    c'' = w^2 c - kappa (c - u) - beta c' and the ZMP p = c - c''/w^2 is proportional to the
    deflection. Left alone the robot rings after an impact (Fig. 6a). Full state feedback of the
    estimated state onto the commanded CoM,
        u = c_ref - k_pos (c - c_ref) - k_vel (c' - c'_ref),
    assigns the new stiffness kappa (1 + k_pos) and damping beta + kappa k_vel (Fig. 6b).
    `damping_gains` computes (k_pos, k_vel) from the identified kappa, beta and the wanted
    stiffness ratio and damping ratio.
(b) Contact force control (§VI-B2, [8], [14]). Capture-point feedback gives the desired ZMP
        cZMP = p_ref + k_cp (xi - xi_ref),  xi = c + c'/w,
    clamped to the support. In single support the stance sole's CoP target is the cZMP; in double
    support a small QP (osqp, set up once, warm-started) splits the vertical force and the CoP of the
    two soles so that their resultant is at the cZMP, preferring the split given by where the cZMP
    lies between the feet. Each sole's CoP is then produced by the ankle: either by ankle damping
    (admittance) control of the ankle pitch/roll set points, or, in `ankle_mode = "torque"`, as
    the ankle torque tau_pitch = f_z cop_x + h f_x, tau_roll = -(f_z cop_y + h f_y) (the measured
    vertical and horizontal sole forces, h the ankle height), which the controller turns into a
    set point of the position servo from the encoder: q* = q + (tau + k_v q') / k_p. The vertical
    force split follows by leg-length control: a feed-forward of the legs' vertical compliance
    (each sole lowered by f_des / k_leg: without it the just-landed sole takes its load only after
    the slow feedback has pushed it the ~4 mm the other leg sags, and the ZMP lags the transfer)
    plus the foot force difference feedback ([8]: d(dz)/dt from the force-difference error,
    leaking to zero); a swing sole touching down early is lifted by its force / k_td.
(c) Vertical damping: the commanded CoM height gets -k_z (z_c' - z_c'_ref) (measured through the
    soles' total vertical force, see `update`), which damps the bounce of the body on its stiff,
    lightly damped legs after a touchdown (the force oscillation it causes moves every sole's CoP).

Each part switches off in `StabilizerConfig` so its effect can be shown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

import robot
from robot.side import LEFT, RIGHT

ANKLE_MODES = ("admittance", "torque")
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED,)


@dataclass(frozen=True)
class StabilizerConfig:
    # (a) vibration damping on the compliant LIPM
    damping_enabled: bool = True
    # compliant LIPM identified from the free response to a small push (x, y): kappa and beta
    # (tests/motion_pc/test_stabilizer_sim.py re-identifies them and checks these values)
    clipm_stiffness_per_s2: tuple[float, float] = (257.0, 385.0)  # [1/s^2] kappa
    clipm_damping_per_s: tuple[float, float] = (1.43, 2.61)  # [1/s] beta (servo + contact damping)
    damping_stiffness_ratio: float = 1.0  # new kappa / identified kappa (paper: keep or lower)
    damping_ratio: float = 0.5  # wanted damping ratio of the deflection mode
    damping_max_m: float = 0.04  # [m] bound of the commanded CoM correction
    damping_cutoff_hz: float = 20.0  # [Hz] low-pass of the correction (keeps contact chatter out)
    # (b) capture-point feedback -> cZMP
    cp_feedback_enabled: bool = True
    cp_gain: float = 1.5  # k_cp (> 1: the capture-point error converges at w (k_cp - 1))
    sole_margin_m: float = 0.015  # [m] CoP targets stay this far inside the sole
    # (b) ankle control (CoP tracking)
    ankle_enabled: bool = True
    # "torque": ankle torque from the CoP target through the servo model (loaded soles), with the
    # admittance below for the rest of the load range; "admittance": the admittance alone
    ankle_mode: str = "torque"
    ankle_torque_load_ratio: float = 0.3  # torque mode: full weight from f_z >= this * weight
    ankle_gain_rad_per_nms: float = 0.05  # [rad / (N m s)] d(theta)/dt per N m of torque error
    ankle_leak_s: float = 0.5  # [s] time constant pulling the correction back to zero
    ankle_max_rad: float = 0.15  # [rad]
    # (b) leg-length force control: compliance feed-forward and foot force difference feedback
    force_enabled: bool = True
    # [N/m] vertical stiffness of a stance leg (servos + contact); 0: no feed-forward. 70 kN/m: the
    # CoM sags ~4 mm under the full weight on one leg
    leg_stiffness_n_per_m: float = 70000.0
    force_gain_m_per_ns: float = 8e-4  # [m / (N s)] d(dz)/dt per N of force-difference error
    force_leak_s: float = 0.3  # [s]
    force_max_m: float = 0.03  # [m]
    # [N/m] touchdown compliance of a swing sole touching early (0: off), its filter and leak
    touchdown_stiffness_n_per_m: float = 35000.0
    touchdown_filter_s: float = 0.005  # [s]
    touchdown_leak_s: float = 0.04  # [s]
    # (c) vertical damping of the commanded CoM height
    vertical_damping_enabled: bool = True
    vertical_damping_s: float = 0.02  # [s] k_z: CoM height correction per m/s of vertical velocity
    vertical_leak_s: float = 0.2  # [s] time constant pulling the correction back to zero
    vertical_max_m: float = 0.01  # [m] bound of that correction
    qp_enabled: bool = True  # False: split by the cZMP's position between the feet only
    qp_zmp_weight: float = 100.0  # weight of the resultant-at-cZMP residual (forces scaled by 1/F)
    qp_split_weight: float = 1e-3  # weight of the preferred force split
    qp_cop_weight: float = 1e-2  # weight of the CoPs' distance from the sole centres

    def __post_init__(self) -> None:
        if self.ankle_mode not in ANKLE_MODES:
            raise ValueError(f"ankle_mode must be one of {ANKLE_MODES}, got {self.ankle_mode!r}")
        if self.leg_stiffness_n_per_m < 0 or self.ankle_torque_load_ratio <= 0:
            raise ValueError("need leg_stiffness_n_per_m >= 0 and ankle_torque_load_ratio > 0")


def damping_gains(
    kappa: float, beta: float, stiffness_ratio: float, damping_ratio: float, omega: float
) -> tuple[float, float]:
    """(k_pos, k_vel) of the state feedback u = c_ref - k_pos e - k_vel e' that gives the
    deflection mode of the compliant LIPM c'' = w^2 c - kappa (c - u) - beta c' the stiffness
    `stiffness_ratio` * kappa and the damping ratio `damping_ratio` (§VI-B1)."""
    k_new = stiffness_ratio * kappa
    wn = math.sqrt(max(k_new - omega * omega, 1e-6))
    k_pos = k_new / kappa - 1.0
    k_vel = max(0.0, (2.0 * damping_ratio * wn - beta) / kappa)
    return k_pos, k_vel


class ForceDistributionQP:
    """Double-support split of the vertical force and CoPs (osqp; variables f_L, f_R, u_L, u_R).

    u_i = f_i * cop_i (sole frame, 2D) keeps the problem linear: the resultant ZMP condition
    sum_i f_i (p_i - p_d) + R_i u_i = 0 is a least-squares term, the CoP box |u_i| <= half-size f_i and
    f_L + f_R = F are constraints. Only P and q change between ticks.
    """

    def __init__(self, cfg: StabilizerConfig):
        self.cfg = cfg
        hx = robot.SOLE_SIZE_M[0] / 2 - cfg.sole_margin_m
        hy = robot.SOLE_SIZE_M[1] / 2 - cfg.sole_margin_m
        # rows: f_L + f_R = F; 4 CoP half-planes per foot; f_i >= 0
        A = np.zeros((11, 6))
        A[0, 0] = A[0, 1] = 1.0
        r = 1
        for k, (fi, ui) in enumerate(((0, 2), (1, 4))):
            del k
            for j, h in ((0, hx), (1, hy)):
                A[r, ui + j], A[r, fi] = 1.0, -h
                A[r + 1, ui + j], A[r + 1, fi] = -1.0, -h
                r += 2
        A[9, 0] = 1.0
        A[10, 1] = 1.0
        self._l = np.full(11, -np.inf)
        self._u = np.zeros(11)
        self._l[9] = self._l[10] = 0.0
        self._u[9] = self._u[10] = np.inf
        self._iu = np.triu_indices(6)
        P0 = np.triu(np.ones((6, 6)))
        self._P = sp.csc_matrix(P0)
        # CSC of a dense upper triangle: column-major order of the (row <= col) entries
        order = np.lexsort((self._iu[0], self._iu[1]))
        self._rows, self._cols = self._iu[0][order], self._iu[1][order]
        self._G = np.zeros((2, 6))
        self._H = np.zeros((6, 6))
        self._q = np.zeros(6)
        self._reg = np.array(
            [
                cfg.qp_split_weight,
                cfg.qp_split_weight,
                cfg.qp_cop_weight,
                cfg.qp_cop_weight,
                cfg.qp_cop_weight,
                cfg.qp_cop_weight,
            ]
        )
        self.solver = osqp.OSQP()
        self.solver.setup(
            self._P,
            self._q,
            sp.csc_matrix(A),
            self._l,
            self._u,
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=200,
        )
        self.x = np.zeros(6)
        self.ok = False

    def solve(
        self, F: float, p_d: np.ndarray, p: np.ndarray, yaw: np.ndarray, f_pref_left: float
    ) -> np.ndarray:
        """x = (f_L, f_R, u_Lx, u_Ly, u_Rx, u_Ry) for total force F [N], cZMP p_d (2,), sole centres
        p (2, 2) and yaws (2,) in world; `f_pref_left` [N] the preferred left force."""
        cfg = self.cfg
        G = self._G
        # scale: forces by 1/F so the numbers stay O(1)
        for k in range(2):
            G[0, k] = p[k, 0] - p_d[0]
            G[1, k] = p[k, 1] - p_d[1]
            c, s = math.cos(yaw[k]), math.sin(yaw[k])
            j = 2 + 2 * k
            G[0, j], G[0, j + 1] = c, -s
            G[1, j], G[1, j + 1] = s, c
        H = self._H
        np.dot(G.T, G, out=H)
        H *= 2.0 * cfg.qp_zmp_weight
        H[np.diag_indices(6)] += 2.0 * self._reg
        q = self._q
        q[:] = 0.0
        q[0] = -2.0 * cfg.qp_split_weight * f_pref_left / F
        q[1] = -2.0 * cfg.qp_split_weight * (1.0 - f_pref_left / F)
        self._l[0] = self._u[0] = 1.0
        self.solver.update(Px=H[self._rows, self._cols], q=q, l=self._l, u=self._u)
        res = self.solver.solve(raise_error=False)
        self.ok = res.info.status_val in _SOLVED
        if self.ok:
            self.x[:] = res.x
            self.x *= F
        return self.x


class Stabilizer:
    """Per-tick stabiliser. Outputs (preallocated): `dcom` (2,) commanded-CoM correction [m],
    `dcom_z` commanded-CoM height correction [m], `ankle_dq` (2, 2) ankle (pitch, roll) set-point
    offsets per foot [rad], `ankle_tau` (2, 2) ankle (pitch, roll) torques [N m] with their weight
    `ankle_tau_weight` (2,) (0: position control with `ankle_dq`, 1: torque), `dz` (2,) sole
    height offsets [m] (their difference part) and `dz_common` [m] (added to both), and for logging `czmp` (2,), `f_des` (2,), `cop_des` (2, 2)."""

    def __init__(
        self, cfg: StabilizerConfig, dt_s: float, omega: float, mass_kg: float = robot.TOTAL_MASS_KG
    ):
        self.cfg = cfg
        self.dt = dt_s
        self.omega = omega
        self.mass = mass_kg
        self.weight_n = mass_kg * robot.GRAVITY_MPS2
        gains = [
            damping_gains(
                cfg.clipm_stiffness_per_s2[j],
                cfg.clipm_damping_per_s[j],
                cfg.damping_stiffness_ratio,
                cfg.damping_ratio,
                omega,
            )
            for j in range(2)
        ]
        self.k_pos = (gains[0][0], gains[1][0])  # per axis x, y
        self.k_vel = (gains[0][1], gains[1][1])
        self.qp = ForceDistributionQP(cfg)
        self._damp_alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.damping_cutoff_hz * dt_s)
        self._hx = robot.SOLE_SIZE_M[0] / 2 - cfg.sole_margin_m
        self._hy = robot.SOLE_SIZE_M[1] / 2 - cfg.sole_margin_m
        self.dcom = np.zeros(2)
        self.dcom_z = 0.0
        self._dcz = 0.0
        self.dz_common = 0.0
        self._td = np.zeros(2)
        self._td_alpha = 1.0 - math.exp(-dt_s / cfg.touchdown_filter_s)
        self.ankle_dq = np.zeros((2, 2))
        self.ankle_tau = np.zeros((2, 2))
        self.ankle_tau_weight = np.zeros(2)
        self.dz = np.zeros(2)
        self._dz_diff = 0.0
        self.czmp = np.zeros(2)
        self.f_des = np.zeros(2)
        self.cop_des = np.zeros((2, 2))
        self._pw = np.zeros((2, 2))
        self._yaw = np.zeros(2)

    def reset(self) -> None:
        self.dcom[:] = 0.0
        self.dcom_z = 0.0
        self._dcz = 0.0
        self.dz_common = 0.0
        self._td[:] = 0.0
        self.ankle_dq[:] = 0.0
        self.ankle_tau[:] = 0.0
        self.ankle_tau_weight[:] = 0.0
        self.dz[:] = 0.0
        self._dz_diff = 0.0

    def update(
        self,
        contact: tuple[bool, bool],
        feet: np.ndarray,
        com: np.ndarray,
        comd: np.ndarray,
        com_ref: np.ndarray,
        comd_ref: np.ndarray,
        zmp_ref: np.ndarray,
        fz: np.ndarray,
        cop_local: np.ndarray,
        fxy: np.ndarray | None = None,
        comdd_z_ref: float = 0.0,
    ) -> None:
        """One tick. `contact`: which soles support; `feet` (2, 4) their reference poses (x, y, z, yaw);
        `com`, `comd` estimated (xy, or xyz for the vertical damping), `com_ref`, `comd_ref`,
        `zmp_ref` the pattern's (xy); `fz` (2,), `cop_local` (2, 2) and `fxy` (2, 2, sole frame;
        None = 0) measured per sole; `comdd_z_ref` the commanded CoM height's acceleration [m/s^2]
        (stairs: the vertical damping lets the planned vertical motion through)."""
        cfg, om, dt = self.cfg, self.omega, self.dt
        # (a) vibration damping: state feedback onto the commanded CoM
        if cfg.damping_enabled:
            a = self._damp_alpha
            for j in range(2):
                v = -self.k_pos[j] * (com[j] - com_ref[j]) - self.k_vel[j] * (comd[j] - comd_ref[j])
                v = min(cfg.damping_max_m, max(-cfg.damping_max_m, v))
                self.dcom[j] += a * (v - self.dcom[j])
        else:
            self.dcom[:] = 0.0
        # (b) capture point feedback -> cZMP
        cz = self.czmp
        if cfg.cp_feedback_enabled:
            for j in range(2):
                xi = com[j] + comd[j] / om
                xi_ref = com_ref[j] + comd_ref[j] / om
                cz[j] = zmp_ref[j] + cfg.cp_gain * (xi - xi_ref)
        else:
            cz[0], cz[1] = zmp_ref[0], zmp_ref[1]
        # desired force and CoP of each sole
        n_contact = int(contact[0]) + int(contact[1])
        if n_contact == 1:
            k = LEFT if contact[LEFT] else RIGHT
            self.f_des[k], self.f_des[1 - k] = self.weight_n, 0.0
            self._cop_of(k, feet[k], cz[0], cz[1])
            self.cop_des[1 - k] = 0.0
        elif n_contact == 2:
            self._split(feet, cz)
        else:
            self.f_des[:] = 0.0
            self.cop_des[:] = 0.0
        # ankle damping control: CoP error -> ankle set-point rate
        leak = dt / cfg.ankle_leak_s
        g = cfg.ankle_gain_rad_per_nms * dt
        lim = cfg.ankle_max_rad
        for k in range(2):
            dq = self.ankle_dq[k]
            if cfg.ankle_enabled and contact[k] and fz[k] > 0.1 * self.weight_n:
                # torque errors about the sole's y (pitch) and x (roll): f (cop_des - cop)
                ex = fz[k] * (self.cop_des[k, 0] - cop_local[k, 0])
                ey = fz[k] * (self.cop_des[k, 1] - cop_local[k, 1])
                dq[0] += g * ex - leak * dq[0]
                dq[1] += -g * ey - leak * dq[1]
            else:
                dq[0] -= leak * dq[0]
                dq[1] -= leak * dq[1]
            dq[0] = min(lim, max(-lim, dq[0]))
            dq[1] = min(lim, max(-lim, dq[1]))
        # ankle torques (torque mode): the CoP target at the measured load
        h = robot.ANKLE_HEIGHT_M
        torque_mode = cfg.ankle_enabled and cfg.ankle_mode == "torque"
        full = cfg.ankle_torque_load_ratio * self.weight_n
        for k in range(2):
            if torque_mode and contact[k] and fz[k] > 0.0:
                fx = fxy[k, 0] if fxy is not None else 0.0
                fy = fxy[k, 1] if fxy is not None else 0.0
                self.ankle_tau[k, 0] = fz[k] * self.cop_des[k, 0] + h * fx
                self.ankle_tau[k, 1] = -(fz[k] * self.cop_des[k, 1] + h * fy)
                self.ankle_tau_weight[k] = min(1.0, fz[k] / full)
            else:
                self.ankle_tau[k] = 0.0
                self.ankle_tau_weight[k] = 0.0
        # foot force difference control (leg length)
        if cfg.force_enabled and n_contact == 2:
            err = (self.f_des[0] - self.f_des[1]) - (fz[0] - fz[1])
            self._dz_diff += (
                cfg.force_gain_m_per_ns * dt * err - dt / cfg.force_leak_s * self._dz_diff
            )
        else:
            self._dz_diff -= dt / cfg.force_leak_s * self._dz_diff
        self._dz_diff = min(cfg.force_max_m, max(-cfg.force_max_m, self._dz_diff))
        # more force wanted on the left: lengthen the left leg (sole lower), shorten the right
        self.dz[0] = -0.5 * self._dz_diff
        self.dz[1] = 0.5 * self._dz_diff
        # compliance feed-forward: each sole lowered by f_des / k_leg, split into the difference
        # part (in `dz`) and the part common to both soles (`dz_common`, half the weight's sag)
        self.dz_common = 0.0
        if cfg.force_enabled and cfg.leg_stiffness_n_per_m > 0.0 and n_contact > 0:
            c = 1.0 / cfg.leg_stiffness_n_per_m
            half = 0.5 * self.weight_n
            self.dz[0] -= c * (self.f_des[0] - half)
            self.dz[1] -= c * (self.f_des[1] - half)
            self.dz_common = -c * half
        # touchdown compliance: a swing sole that meets the ground before its single support ends
        # is lifted by f_z / k_td (filtered), so it does not take weight before the double support
        # asks for it; the lift leaks out once the foot is in contact
        for k in range(2):
            if cfg.force_enabled and cfg.touchdown_stiffness_n_per_m > 0.0 and not contact[k]:
                target = max(fz[k], 0.0) / cfg.touchdown_stiffness_n_per_m
                self._td[k] += self._td_alpha * (target - self._td[k])
            else:
                self._td[k] -= dt / cfg.touchdown_leak_s * self._td[k]
            self.dz[k] += self._td[k]
        # (c) vertical damping, from the soles' forces: M z'' = sum f_z - W, so the admittance
        # d(dcom_z)/dt = -k_z (sum f_z - W) / M (leaking to zero) is -k_z z' at the bounce's
        # frequencies, without differentiating the kinematic height (which jumps with a rocking sole)
        if cfg.vertical_damping_enabled and n_contact > 0:
            f = (fz[0] if contact[0] else 0.0) + (fz[1] if contact[1] else 0.0)
            self._dcz += (
                -cfg.vertical_damping_s * ((f - self.weight_n) / self.mass - comdd_z_ref) * dt
            )
            self._dcz -= dt / cfg.vertical_leak_s * self._dcz
            self._dcz = min(cfg.vertical_max_m, max(-cfg.vertical_max_m, self._dcz))
        else:
            self._dcz -= dt / cfg.vertical_leak_s * self._dcz
        self.dcom_z = self._dcz

    def _cop_of(self, k: int, foot: np.ndarray, zx: float, zy: float) -> None:
        """CoP target of sole k: the point (zx, zy) in the sole frame, clamped inside the sole."""
        c, s = math.cos(foot[3]), math.sin(foot[3])
        dx, dy = zx - foot[0], zy - foot[1]
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        self.cop_des[k, 0] = min(self._hx, max(-self._hx, lx))
        self.cop_des[k, 1] = min(self._hy, max(-self._hy, ly))

    def _split(self, feet: np.ndarray, cz: np.ndarray) -> None:
        F = self.weight_n
        pl, pr = feet[LEFT], feet[RIGHT]
        ex, ey = pl[0] - pr[0], pl[1] - pr[1]
        d2 = ex * ex + ey * ey
        a = ((cz[0] - pr[0]) * ex + (cz[1] - pr[1]) * ey) / d2 if d2 > 1e-9 else 0.5
        a = min(1.0, max(0.0, a))
        if self.cfg.qp_enabled:
            pw, yaw = self._pw, self._yaw
            for k in range(2):
                pw[k, 0], pw[k, 1], yaw[k] = feet[k, 0], feet[k, 1], feet[k, 3]
            x = self.qp.solve(F, cz, pw, yaw, a * F)
            if self.qp.ok:
                for k in range(2):
                    f = max(x[k], 0.0)
                    self.f_des[k] = f
                    if f > 1e-3 * F:
                        self.cop_des[k, 0] = min(self._hx, max(-self._hx, x[2 + 2 * k] / f))
                        self.cop_des[k, 1] = min(self._hy, max(-self._hy, x[3 + 2 * k] / f))
                    else:
                        self.cop_des[k] = 0.0
                return
        # fallback / QP off: split by position, each CoP towards the cZMP
        self.f_des[LEFT], self.f_des[RIGHT] = a * F, (1.0 - a) * F
        for k in range(2):
            self._cop_of(k, feet[k], cz[0], cz[1])
