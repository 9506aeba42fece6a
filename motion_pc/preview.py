"""Preview control of the cart-table model (Kajita et al. 2003, paper §VI-A [12], [13]).

The CoM obeys the linear inverted pendulum in each horizontal axis, written as a cart on a table
with the CoM jerk as input (dt = control period):

    x(k+1) = A x(k) + B u(k),   x = (com, comd, comdd),   p(k) = C x(k) = com - zc/g * comdd

The controller minimises sum(q_e e^2 + q_x |dx|^2 + r du^2) with e = p - p_ref over the augmented
(integral-error) system of Katayama et al.; the gains come once from the discrete algebraic Riccati
equation:

    u(k) = -Gi * sum_{i<=k} e(i) - Gx x(k) - sum_{j=1}^{N-1} Gd(j) p_ref(k + j)

Short cycle (paper §VI-A, [13]): the reference is rebuilt from the Step Data Buffer and `step` is
called every tick, so a footstep changed mid-swing alters the CoM from the next tick on, while the
state integrator keeps position, velocity and acceleration continuous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numba import njit


@dataclass(frozen=True)
class PreviewConfig:
    """Cart-table preview controller."""

    dt_s: float = 0.002  # [s] control period
    horizon_s: float = 1.6  # [s] reference rows N = round(horizon_s / dt_s) (row 0 = now)
    com_height_m: float = 0.62  # [m] LIPM height zc above the support
    g: float = 9.81  # [m/s^2]
    q_e: float = 1.0  # weight of the ZMP error
    q_x: float = 0.0  # weight of the state increments
    r: float = 1e-6  # weight of the jerk increment

    def __post_init__(self) -> None:
        if self.dt_s <= 0 or self.horizon_s < 2 * self.dt_s:
            raise ValueError("need dt_s > 0 and horizon_s >= 2 dt_s")
        if self.com_height_m <= 0 or self.g <= 0:
            raise ValueError("com_height_m and g must be > 0")
        if self.q_e <= 0 or self.q_x < 0 or self.r <= 0:
            raise ValueError("need q_e > 0, q_x >= 0, r > 0")

    @property
    def n(self) -> int:
        """Rows of the ZMP reference the controller reads."""
        return int(round(self.horizon_s / self.dt_s))


def cart_table(cfg: PreviewConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A (3, 3), B (3,), C (3,) of the discrete cart-table model (jerk input)."""
    dt = cfg.dt_s
    a = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    b = np.array([dt**3 / 6.0, dt * dt / 2.0, dt])
    c = np.array([1.0, 0.0, -cfg.com_height_m / cfg.g])
    return a, b, c


@dataclass(frozen=True)
class PreviewGains:
    """Gains of the preview law and the Riccati solution they come from."""

    gi: float  # integral-error gain
    gx: np.ndarray  # (3,) state gain
    gd: np.ndarray  # (N - 1,) preview gains for p_ref(k + 1) ... p_ref(k + N - 1)
    p: np.ndarray  # (4, 4) DARE solution of the augmented system


def preview_gains(cfg: PreviewConfig) -> PreviewGains:
    """Gi, Gx, Gd from the DARE of the augmented system (Kajita et al. 2003; Katayama et al. 1985)."""
    a, b, c = cart_table(cfg)
    at = np.zeros((4, 4))
    at[0, 0] = 1.0
    at[0, 1:] = c @ a
    at[1:, 1:] = a
    bt = np.zeros((4, 1))
    bt[0, 0] = c @ b
    bt[1:, 0] = b
    qt = np.diag([cfg.q_e, cfg.q_x, cfg.q_x, cfg.q_x])
    rt = np.array([[cfg.r]])
    p = scipy.linalg.solve_discrete_are(at, bt, qt, rt)
    s_inv = 1.0 / float(cfg.r + (bt.T @ p @ bt)[0, 0])
    k = s_inv * (bt.T @ p @ at)[0]  # (4,) = [Gi, Gx]
    gi = float(k[0])
    gx = k[1:].copy()
    ac = at - bt @ k[None, :]
    n_prev = cfg.n - 1
    gd = np.zeros(n_prev)
    it = np.array([1.0, 0.0, 0.0, 0.0])
    x = -ac.T @ p @ it
    gd[0] = -gi
    bt_row = bt[:, 0] * s_inv
    for j in range(1, n_prev):
        gd[j] = bt_row @ x
        x = ac.T @ x
    return PreviewGains(gi, gx, gd, p)


@njit(cache=True, nogil=True)
def _step(zmp_ref, x, xp, dx, xn, bu, e, u, du, tmp, zmp, gd_diff, gx, gi, a, b_col, c):
    """`PreviewController.step`'s arithmetic, compiled (numba: a third of the numpy calls' time,
    the same BLAS products, docs/2026-12-22-compiled-kinematics.md)."""
    np.subtract(zmp, zmp_ref[0], e)
    du[:] = np.dot(gd_diff, zmp_ref)
    np.subtract(x, xp, dx)
    tmp[:] = np.dot(gx, dx)
    du += tmp
    np.multiply(e, gi, tmp)
    du += tmp
    u -= du
    xp[:, :] = x
    xn[:, :] = np.dot(a, x)
    np.multiply(b_col, u, bu)
    np.add(xn, bu, x)
    zmp[:] = np.dot(c, x)


class PreviewController:
    """Both horizontal axes of the cart-table under preview control; allocation-free `step`.

    The law is applied in its incremental form, with the reference increments taken inside the
    current window (row j minus row j - 1):

        du(k) = -Gi e(k) - Gx (x(k) - x(k-1)) - sum_j Gd(j) (p_ref(k+j) - p_ref(k+j-1))
        u(k) = u(k-1) + du(k)

    For a reference that only slides along, this equals the summed form above. When the
    reference is rewritten (new footsteps from the SDB, or walking starts from standing), it is
    the optimal continuation from the current state towards the *new* plan, instead of treating
    the whole new plan as a sudden step (which the summed form does, with ZMP excursions of metres
    when walking starts).

    State columns are x and y: `com`, `comd`, `comdd` (2,) are views of the state, `zmp` (2,) the
    cart-table ZMP of the current state, `jerk` (2,) the last input, `zmp_error` (2,) p - p_ref of
    the last step.
    """

    def __init__(self, cfg: PreviewConfig | None = None, gains: PreviewGains | None = None):
        self.cfg = cfg or PreviewConfig()
        self.gains = gains or preview_gains(self.cfg)
        self.n = self.cfg.n
        if self.gains.gd.shape != (self.n - 1,):
            raise ValueError(f"gains for {self.gains.gd.shape[0] + 1} rows, config has {self.n}")
        a, b, c = cart_table(self.cfg)
        self._a = a
        self._a_inv = np.linalg.inv(a)
        self._b_col = b[:, None].copy()  # (3, 1)
        self._c = c
        self._gi = self.gains.gi
        self._gx = self.gains.gx.copy()
        # sum_j Gd(j) (r[j] - r[j-1]) = sum_m r[m] (f[m] - f[m+1]), f[0] = f[N] = 0, f[j] = Gd(j)
        f = np.zeros(self.n + 1)
        f[1 : self.n] = self.gains.gd
        self._gd_diff = f[: self.n] - f[1:]
        self._x = np.zeros((3, 2))
        self._xp = np.zeros((3, 2))  # state of the previous tick
        self._xn = np.zeros((3, 2))
        self._bu = np.zeros((3, 2))
        self._dx = np.zeros((3, 2))
        self._e = np.zeros(2)
        self._u = np.zeros(2)
        self._du = np.zeros(2)
        self._tmp = np.zeros(2)
        self.zmp = np.zeros(2)
        self.jerk = self._u
        self.zmp_error = self._e
        self.com = self._x[0]
        self.comd = self._x[1]
        self.comdd = self._x[2]
        self.ticks = 0

    def reset(
        self,
        com_xy: tuple[float, float] | np.ndarray,
        comd_xy: tuple[float, float] | np.ndarray = (0.0, 0.0),
        comdd_xy: tuple[float, float] | np.ndarray = (0.0, 0.0),
    ) -> None:
        """Set the state (previous input zero, previous state consistent with it)."""
        self._x[0] = com_xy
        self._x[1] = comd_xy
        self._x[2] = comdd_xy
        if not np.all(np.isfinite(self._x)):
            raise ValueError("non-finite preview state")
        np.dot(self._a_inv, self._x, out=self._xp)  # x = A x_prev + B * 0
        np.dot(self._c, self._x, out=self.zmp)
        self._u[:] = 0.0
        self._e[:] = 0.0
        self.ticks = 0

    def step(self, zmp_ref: np.ndarray) -> None:
        """Advance one dt given the (N, 2) ZMP reference, row j = p_ref at now + j dt."""
        if zmp_ref.shape != (self.n, 2):
            raise ValueError(f"zmp_ref must be ({self.n}, 2), got {zmp_ref.shape}")
        _step(
            zmp_ref,
            self._x,
            self._xp,
            self._dx,
            self._xn,
            self._bu,
            self._e,
            self._u,
            self._du,
            self._tmp,
            self.zmp,
            self._gd_diff,
            self._gx,
            self._gi,
            self._a,
            self._b_col,
            self._c,
        )
        self.ticks += 1
