"""The retarget deadband: footsteps of a new plan that moved less than map noise keep their held pose.

Beyond the paper (§VI-A rewrites the Step Data Buffer with every plan): every change of the queue
moves the preview's ZMP reference, and mid-swing the swing itself, so a footstep a new plan moved
by less than the deadband is held where it was. The held prefix stops at the first footstep that
really moved: the later ones were planned from it and are taken as they are.
"""

from __future__ import annotations

import math

import numpy as np

from motion_pc.sdb import F_SIDE, F_X, F_Y, F_YAW, F_Z, StepDataBuffer


def snap_to_held(
    rows: np.ndarray,
    sdb: StepDataBuffer,
    *,
    swinging: bool,
    deadband_m: float,
    deadband_rad: float,
    target_invalid: bool = False,
) -> int:
    """Give the leading footsteps of `rows` (N, 7 footstep rows, in place) that moved less than the
    deadband from the SDB's the held pose; returns how many were held.

    The swing under way (`swinging`, row 0) ignores yaw-only changes: a late turn of the foot costs
    balance and buys no safety. With `target_invalid` (vision found the swing's landing target not
    valid on its map, `FootstepArray.target_invalid`) row 0 is never held: the move is not noise.
    """
    same = 0
    for i in range(min(len(rows), sdb.n_steps)):
        if i == 0 and swinging and target_invalid:
            break
        cur = sdb.peek(i)
        yaw_ok = (i == 0 and swinging) or abs(rows[i, F_YAW] - cur[F_YAW]) < deadband_rad
        if (
            int(cur[F_SIDE]) == int(rows[i, F_SIDE])
            and math.hypot(rows[i, F_X] - cur[F_X], rows[i, F_Y] - cur[F_Y]) < deadband_m
            and abs(rows[i, F_Z] - cur[F_Z]) < deadband_m
            and yaw_ok
        ):
            rows[i, F_X : F_YAW + 1] = cur[F_X : F_YAW + 1]
            same += 1
        else:
            break
    return same
