"""Plan intake: which of an answer's footsteps still lie ahead when it arrives, as SDB rows.

An answer names footsteps from the one that was next to land when its request was sent. Footsteps
that landed since (a lift-off happened in between) are dropped, and what is left becomes SDB rows
(side index, x, y, z, yaw, single- and double-support time). The deadband merge onto what the SDB
holds is `motion_pc.deadband.snap_to_held`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robot.side import SIDE_INDEX
from shared.messages import Footstep


def next_liftoff(liftoffs: int, single_support: bool) -> int:
    """The lift-off number of the next footstep to land: the swing's own in single support."""
    return liftoffs if single_support else liftoffs + 1


def rows_ahead(
    footsteps: Sequence[Footstep],
    planned_from: int,
    now_from: int,
    out: np.ndarray,
    t_single_s: float,
    t_double_s: float,
) -> int:
    """Write the footsteps still ahead into `out` (N, 7) and return how many (0: none).

    `planned_from` is the lift-off number of `footsteps[0]` when the request was sent, `now_from`
    that of the next footstep to land now (`next_liftoff`); `out` bounds the count."""
    skip = now_from - planned_from
    if skip < 0:
        return 0
    steps = footsteps[skip:]
    n = min(len(steps), out.shape[0])
    for i in range(n):
        f = steps[i]
        out[i] = (SIDE_INDEX[f.side], f.x, f.y, f.z, f.yaw, t_single_s, t_double_s)
    return n
