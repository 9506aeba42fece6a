"""When a swing's landing target may be trusted though the map cannot show it: hidden by the swing
foot itself, or partly out of view, while what is seen of it still holds (no bus)."""

from __future__ import annotations

import math

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from vision_pc.conversions import MapEntry

TRUST_MARGIN_M = 0.01  # [m] a trusted target's visible part must hold this far beyond its sole


def _sole_points(
    x: float,
    y: float,
    z: float,
    yaw: float,
    nx: int = 7,
    ny: int = 4,
    sole: tuple[float, float] = (SOLE_LENGTH_M, SOLE_WIDTH_M),
) -> np.ndarray:
    """(nx * ny, 3) points spread over a sole's rectangle (edges included), world frame."""
    u = np.linspace(-sole[0] / 2, sole[0] / 2, nx)
    v = np.linspace(-sole[1] / 2, sole[1] / 2, ny)
    uu, vv = (a.ravel() for a in np.meshgrid(u, v))
    c, s_ = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * uu - s_ * vv, y + s_ * uu + c * vv, np.full(uu.shape, z)], -1)


def _hidden_by_foot(
    entry: MapEntry,
    pts: np.ndarray,
    yaw: float,
    swing_pos: tuple[float, float, float],
    foot_half_m: tuple[float, float, float],
) -> np.ndarray:
    """Which of `pts` the swing foot (a box at `swing_pos`, turned by `yaw`) hides from the camera."""
    sx, sy, sz = (float(v) for v in swing_pos)
    cam = entry.T_world_cam[:3, 3]
    # the segment camera -> point in the foot box's frame (axes along the target's yaw)
    c, s_ = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, s_, 0.0], [-s_, c, 0.0], [0.0, 0.0, 1.0]])
    hx, hy, hz = foot_half_m
    centre = np.array([sx, sy, sz + hz])
    o = rot @ (cam - centre)
    d = (pts - cam) @ rot.T
    half = np.array([hx, hy, hz])
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (-half - o) / d
        t1 = (half - o) / d
    lo = np.nanmax(np.minimum(t0, t1), axis=1)
    hi = np.nanmin(np.maximum(t0, t1), axis=1)
    return (lo <= hi) & (hi > 0.0) & (lo < 0.98)


def in_image(entry: MapEntry, pts: np.ndarray, margin_px: float) -> np.ndarray:
    """Which of `pts` project into the map's image at least `margin_px` inside its border."""
    R, t = entry.T_world_cam[:3, :3], entry.T_world_cam[:3, 3]
    pc = (pts - t) @ R  # world -> optical frame (x right, y down, z forward)
    k = entry.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * pc[:, 0] / pc[:, 2] + k.cx
        v = k.fy * pc[:, 1] / pc[:, 2] + k.cy
    return (
        (pc[:, 2] > 0.05)
        & (u >= margin_px)
        & (u <= k.width - 1 - margin_px)
        & (v >= margin_px)
        & (v <= k.height - 1 - margin_px)
    )


def _visible_part_holds(entry: MapEntry, pts: np.ndarray, z: float) -> bool:
    """Every one of `pts` (seen by the camera) lies on one steppable region at height `z`."""
    if len(pts) == 0:
        return True
    rid, h, _ = entry.grid.query(pts[:, :2])
    return bool((rid >= 0).all() and (rid == rid[0]).all() and np.all(np.abs(h - z) < 0.03))


def target_hidden_by_swing(
    entry: MapEntry,
    target: tuple[float, float, float, float],
    swing_pos: tuple[float, float, float],
    *,
    foot_half_m: tuple[float, float, float] = (0.15, 0.10, 0.08),
) -> bool:
    """Whether the landing target fails on this map only where the swing foot hides it.

    Late in a swing the foot passes between the head camera and the ground it is about to land on,
    so the map has a hole exactly at the target: *unobserved*, not unsafe (like a target out of
    view). Re-targeting because of it sends the foot elsewhere at the worst moment (measured on
    narrow-path: 13 cm moves at 65 % of the swing, then falls). Points over the target's sole are
    tested for a line of sight from the camera through a box around the swing foot (turned like the
    target, grown for the ankle and the mapping's edge erosion); True when some are hidden and every
    visible one still lies on one steppable region at the target's height. A stone that really moved
    leaves visible points off it, so its target is not trusted.
    """
    if entry.T_world_cam is None or entry.intrinsics is None:
        return False
    x, y, z, yaw = (float(v) for v in target)
    pts = _sole_points(x, y, z, yaw)
    hidden = _hidden_by_foot(entry, pts, yaw, swing_pos, foot_half_m)
    return bool(hidden.any()) and _visible_part_holds(entry, pts[~hidden], z)


def target_unobserved(
    entry: MapEntry,
    target: tuple[float, float, float, float],
    swing_pos: tuple[float, float, float] | None,
    *,
    border_px: float = 6.0,
    foot_half_m: tuple[float, float, float] = (0.15, 0.10, 0.08),
) -> bool:
    """Whether the planner should trust the landing target rather than this map: part of its sole
    is unobserved (outside the image, or within `border_px` of its border where the raster thins,
    or hidden by the swing foot) and every part the camera does see still lies on one steppable
    region at the target's height. Trust the hidden, believe the visible: a stone that moved while
    the target was leaving the view (late in a swing the camera loses the ground just ahead of the
    torso) shows its shifted edge on the part still in view, and is not trusted."""
    if entry.T_world_cam is None or entry.intrinsics is None:
        return False
    x, y, z, yaw = (float(v) for v in target)
    # the sole a margin larger: a visible part at the stone's very edge already shows it moved
    sole = (SOLE_LENGTH_M + 2 * TRUST_MARGIN_M, SOLE_WIDTH_M + 2 * TRUST_MARGIN_M)
    pts = _sole_points(x, y, z, yaw, nx=9, ny=5, sole=sole)
    unseen = ~in_image(entry, pts, border_px)
    if swing_pos is not None:
        unseen |= _hidden_by_foot(entry, pts, yaw, swing_pos, foot_half_m)
    return bool(unseen.any()) and _visible_part_holds(entry, pts[~unseen], z)


# ---------------------------------------------------------------------------------------------
# The protocol's state machine, without the bus
