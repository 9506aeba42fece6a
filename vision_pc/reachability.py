"""Kinematic reachability of one footstep from its support footstep (paper §V, Fig. 4-a).

A footstep is expressed relative to the previous footstep of the sequence (the first one relative to
the stance foot), in that foot's frame: `dx` forward, `dy` left, `dyaw`, `dz`. The *lateral*
distance is `dy` measured toward the new footstep's own side (`+dy` for a left foot, `-dy` for a
right one), so in-line stepping (a 0.3 m beam walked one foot in front of the other) is a small
positive lateral distance with a large `dx`.

Two sets of limits live here:

- `StepLimits` are the Motion PC's (its Step Data Buffer refuses footsteps outside them, and limits
  how a landing target may move mid-swing). They are the contract; this module never relaxes them.
- `ReachabilityConfig` is the planner's own reachable region: a strict subset of `StepLimits` with
  small margins, checked when the config is built (`ValueError` otherwise).

Sides are +1 (left) and -1 (right) in arrays, "left"/"right" at the API boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.geometry import wrap_angle
from robot.side import SIDE_SIGN


@dataclass(frozen=True)
class StepLimits:
    """The Motion PC's footstep limits (Step Data Buffer validation), relative to the previous footstep."""

    dx_min_m: float = -0.25
    dx_max_m: float = 0.45
    lateral_min_m: float = 0.07  # toward the new footstep's own side
    lateral_max_m: float = 0.40
    dyaw_max_rad: float = 0.45
    dz_max_m: float = 0.20
    distance_max_m: float = 0.50  # Euclidean (checked in 3-D, which also bounds the horizontal one)
    sole_clearance_m: float = 0.01  # between consecutive soles' rectangles
    sole_length_m: float = SOLE_LENGTH_M
    sole_width_m: float = SOLE_WIDTH_M
    retarget_speed_max_mps: float = 3.0  # |new target - swing foot xy| / remaining swing time
    retarget_lock_s: float = 0.08  # no change of the landing target when less time remains


@dataclass(frozen=True)
class ReachabilityConfig:
    """The planner's reachable region of a support footstep (a subset of `StepLimits`)."""

    dx_min_m: float = -0.15
    dx_max_m: float = 0.42
    lateral_min_m: float = 0.08
    lateral_max_m: float = 0.37
    dyaw_max_rad: float = 0.40
    dz_max_m: float = 0.17
    distance_max_m: float = 0.47
    sole_clearance_m: float = 0.02
    sole_length_m: float = SOLE_LENGTH_M
    sole_width_m: float = SOLE_WIDTH_M
    retarget_speed_max_mps: float = 2.7
    retarget_lock_s: float = 0.10

    def __post_init__(self) -> None:
        bad = self.violations_of(StepLimits())
        if bad:
            raise ValueError(
                "reachable region exceeds the controller's StepLimits: " + "; ".join(bad)
            )

    @classmethod
    def of_limits(cls, lim: StepLimits, margin: float = 0.001) -> ReachabilityConfig:
        """The largest region inside `lim`: each bound `margin` inside the controller's own."""
        return cls(
            dx_min_m=lim.dx_min_m + margin,
            dx_max_m=lim.dx_max_m - margin,
            lateral_min_m=lim.lateral_min_m + margin,
            lateral_max_m=lim.lateral_max_m - margin,
            dyaw_max_rad=lim.dyaw_max_rad - margin,
            dz_max_m=lim.dz_max_m - margin,
            distance_max_m=lim.distance_max_m - margin,
            sole_clearance_m=lim.sole_clearance_m + margin,
            sole_length_m=lim.sole_length_m,
            sole_width_m=lim.sole_width_m,
            retarget_speed_max_mps=lim.retarget_speed_max_mps - 10 * margin,
            retarget_lock_s=lim.retarget_lock_s + margin,
        )

    def violations_of(self, lim: StepLimits) -> list[str]:
        """Where this region is not inside `lim` (empty when it is)."""
        out = []
        if (
            self.dx_min_m < lim.dx_min_m
            or self.dx_max_m > lim.dx_max_m
            or self.dx_min_m >= self.dx_max_m
        ):
            out.append(
                f"dx [{self.dx_min_m}, {self.dx_max_m}] not inside [{lim.dx_min_m}, {lim.dx_max_m}]"
            )
        if (
            self.lateral_min_m < lim.lateral_min_m
            or self.lateral_max_m > lim.lateral_max_m
            or self.lateral_min_m >= self.lateral_max_m
        ):
            out.append(
                f"lateral [{self.lateral_min_m}, {self.lateral_max_m}] not inside "
                f"[{lim.lateral_min_m}, {lim.lateral_max_m}]"
            )
        for name in ("dyaw_max_rad", "dz_max_m", "distance_max_m", "retarget_speed_max_mps"):
            if not 0 < getattr(self, name) <= getattr(lim, name):
                out.append(f"{name}={getattr(self, name)} not in (0, {getattr(lim, name)}]")
        if self.sole_clearance_m < lim.sole_clearance_m:
            out.append(f"sole_clearance_m={self.sole_clearance_m} < {lim.sole_clearance_m}")
        if self.retarget_lock_s < lim.retarget_lock_s:
            out.append(f"retarget_lock_s={self.retarget_lock_s} < {lim.retarget_lock_s}")
        if self.sole_length_m < lim.sole_length_m or self.sole_width_m < lim.sole_width_m:
            out.append("sole smaller than the controller's")
        return out


# ---------------------------------------------------------------------------------------------
# Vectorised geometry


def relative_step(sup_x, sup_y, sup_yaw, x, y, yaw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World poses -> (dx, dy, dyaw) of the new footstep in the support footstep's frame."""
    c, s = np.cos(sup_yaw), np.sin(sup_yaw)
    ex, ey = np.subtract(x, sup_x), np.subtract(y, sup_y)
    return c * ex + s * ey, -s * ex + c * ey, wrap_angle(np.subtract(yaw, sup_yaw))


def step_to_world(sup_x, sup_y, sup_yaw, dx, dy, dyaw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dx, dy, dyaw) in the support footstep's frame -> world (x, y, yaw)."""
    c, s = np.cos(sup_yaw), np.sin(sup_yaw)
    return sup_x + c * dx - s * dy, sup_y + s * dx + c * dy, wrap_angle(np.add(sup_yaw, dyaw))


def sole_separation(
    dx, dy, dyaw, length: float = SOLE_LENGTH_M, width: float = SOLE_WIDTH_M
) -> np.ndarray:
    """Separating-axis gap [m] between the support sole (at the origin) and a sole at (dx, dy, dyaw).

    The largest gap of the projections on the four edge normals: > 0 means disjoint, and the true
    distance between the rectangles is at least this value (so `>= clearance` is conservative).
    """
    hl, hw = length / 2, width / 2
    c, s = np.abs(np.cos(dyaw)), np.abs(np.sin(dyaw))
    # B's extent on A's axes, and A's extent on B's axes
    ext_b = hl * c + hw * s, hl * s + hw * c
    dx, dy = np.asarray(dx), np.asarray(dy)
    g1 = np.abs(dx) - hl - ext_b[0]
    g2 = np.abs(dy) - hw - ext_b[1]
    cb, sb = np.cos(dyaw), np.sin(dyaw)
    ub = np.abs(cb * dx + sb * dy)  # centre offset on B's x axis
    vb = np.abs(-sb * dx + cb * dy)  # on B's y axis
    g3 = ub - hl - (hl * c + hw * s)
    g4 = vb - hw - (hl * s + hw * c)
    return np.maximum(np.maximum(g1, g2), np.maximum(g3, g4))


def reachable(dx, dy, dyaw, dz, side_new, cfg: ReachabilityConfig | StepLimits) -> np.ndarray:
    """Whether steps (support frame) are inside the reachable region `cfg` (vectorised).

    `side_new` is +1/-1 (the new footstep's side). `dz` may be NaN (unknown height) -> False.
    """
    lat = np.asarray(side_new) * dy
    ok = (dx >= cfg.dx_min_m) & (dx <= cfg.dx_max_m)
    ok &= (lat >= cfg.lateral_min_m) & (lat <= cfg.lateral_max_m)
    ok &= np.abs(dyaw) <= cfg.dyaw_max_rad
    ok &= np.abs(dz) <= cfg.dz_max_m
    ok &= dx * dx + dy * dy + dz * dz <= cfg.distance_max_m**2
    ok &= sole_separation(dx, dy, dyaw, cfg.sole_length_m, cfg.sole_width_m) >= cfg.sole_clearance_m
    return ok


# ---------------------------------------------------------------------------------------------
# Scalar checks (what the Step Data Buffer checks; used by tests and for diagnostics)


def step_violations(
    prev: tuple, new: tuple, lim: StepLimits | ReachabilityConfig | None = None
) -> list[str]:
    """Why footstep `new` = (side, x, y, z, yaw) is not allowed after `prev` (empty list: allowed)."""
    lim = lim or StepLimits()
    out = []
    ps, px, py, pz, pyaw = prev
    ns, nx, ny, nz, nyaw = new
    vals = [px, py, pz, pyaw, nx, ny, nz, nyaw]
    if not all(math.isfinite(float(v)) for v in vals):
        return ["not finite"]
    if ns == ps:
        out.append(f"sides do not alternate ({ps} then {ns})")
    dx, dy, dyaw = (float(v) for v in relative_step(px, py, pyaw, nx, ny, nyaw))
    dz = nz - pz
    lat = SIDE_SIGN[ns] * dy
    if not lim.dx_min_m <= dx <= lim.dx_max_m:
        out.append(f"dx={dx:.3f} outside [{lim.dx_min_m}, {lim.dx_max_m}]")
    if not lim.lateral_min_m <= lat <= lim.lateral_max_m:
        out.append(f"lateral={lat:.3f} outside [{lim.lateral_min_m}, {lim.lateral_max_m}]")
    if abs(dyaw) > lim.dyaw_max_rad:
        out.append(f"|dyaw|={abs(dyaw):.3f} > {lim.dyaw_max_rad}")
    if abs(dz) > lim.dz_max_m:
        out.append(f"|dz|={abs(dz):.3f} > {lim.dz_max_m}")
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist > lim.distance_max_m:
        out.append(f"distance={dist:.3f} > {lim.distance_max_m}")
    gap = float(sole_separation(dx, dy, dyaw, lim.sole_length_m, lim.sole_width_m))
    if gap < lim.sole_clearance_m:
        out.append(f"soles closer than {lim.sole_clearance_m} (gap {gap:.3f})")
    return out


def retarget_violations(
    swing_xy: tuple[float, float],
    old_target_xy: tuple[float, float],
    new_target_xy: tuple[float, float],
    remaining_s: float,
    lim: StepLimits | ReachabilityConfig | None = None,
) -> list[str]:
    """Why moving the current swing's landing target from `old` to `new` is not allowed mid-swing."""
    lim = lim or StepLimits()
    moved = (
        math.hypot(new_target_xy[0] - old_target_xy[0], new_target_xy[1] - old_target_xy[1]) > 1e-9
    )
    if not moved:
        return []
    if remaining_s < lim.retarget_lock_s:
        return [f"target changed with {remaining_s:.3f} s left (< {lim.retarget_lock_s})"]
    d = math.hypot(new_target_xy[0] - swing_xy[0], new_target_xy[1] - swing_xy[1])
    if d > lim.retarget_speed_max_mps * remaining_s:
        return [f"retarget needs {d / remaining_s:.2f} m/s > {lim.retarget_speed_max_mps}"]
    return []
