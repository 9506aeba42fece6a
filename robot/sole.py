"""The sole's footprint in the plane: its corners at a pose (what every edge-margin check tests)."""

from __future__ import annotations

import math

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M


def sole_corners(
    x: float, y: float, yaw: float, length: float = SOLE_LENGTH_M, width: float = SOLE_WIDTH_M
) -> np.ndarray:
    """(4, 2) world corners of a sole centred at (x, y) with heading `yaw`."""
    hx, hy = length / 2, width / 2
    loc = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return loc @ np.array([[c, -s], [s, c]]).T + np.array([x, y])
