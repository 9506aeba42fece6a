"""Plan intake: which of an answer's footsteps still lie ahead when it arrives, as SDB rows, and
their write into the Step Data Buffer (`write_plan`).

An answer names footsteps from the one that was next to land when its request was sent. Footsteps
that landed since (a lift-off happened in between) are dropped, and what is left becomes SDB rows
(side index, x, y, z, yaw, single- and double-support time). The deadband merge onto what the SDB
holds is `motion_pc.deadband.snap_to_held`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion_pc.controller import Controller
from motion_pc.deadband import snap_to_held
from motion_pc.sdb import WriteResult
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


@dataclass(frozen=True)
class Intake:
    """What `write_plan` did: `confirmed` (the plan holds what the SDB holds: nothing written), or
    the SDB's `result` for `rows` as written (`previous_index0`: the target before); a deadband
    snap the SDB refused first is in `snap_refused` (reason, rows)."""

    confirmed: bool
    rows: np.ndarray | None = None
    result: WriteResult | None = None
    previous_index0: np.ndarray | None = None
    mid_swing: bool = False  # the swing under way was re-targeted
    snap_refused: tuple[str, list] | None = None


CONFIRMED = Intake(confirmed=True)


def write_plan(
    controller: Controller,
    footsteps: Sequence[Footstep],
    planned_from: int,
    now_from: int,
    out: np.ndarray,
    t_single_s: float,
    t_double_s: float,
    *,
    swinging: bool,
    deadband_m: float,
    deadband_rad: float,
    target_invalid: bool = False,
) -> Intake | None:
    """The footsteps still ahead (`rows_ahead`) into the controller's SDB, snapped to what it holds
    (`snap_to_held`); None when none is ahead. `swinging`: the robot is in single support."""
    n = rows_ahead(footsteps, planned_from, now_from, out, t_single_s, t_double_s)
    if n == 0:
        return None
    sdb = controller.sdb
    rows = out[:n]
    if swinging and sdb.n_steps > 0:
        rows[0, 5:7] = sdb.peek(0)[5:7]  # the swing under way keeps its timing
    planned = rows.copy()  # as vision planned them (each reachable from the one before it)
    same = snap_to_held(
        rows,
        sdb,
        swinging=swinging,
        deadband_m=deadband_m,
        deadband_rad=deadband_rad,
        target_invalid=target_invalid,
    )
    if same == n and n <= sdb.n_steps:
        return CONFIRMED
    prev0 = sdb.peek(0).copy() if sdb.n_steps > 0 else None
    res = controller.write_footsteps(rows, source="planner", from_index=0)
    snap_refused = None
    if not res.ok and same > 0:
        # the later footsteps were planned from vision's footstep `same - 1`, not from the held
        # one it was snapped to (up to the deadband away): a chain that no longer fits the limits
        # is taken as vision planned it, or not at all
        snap_refused = (res.reason, rows.tolist())
        rows = planned
        res = controller.write_footsteps(rows, source="planner", from_index=0)
    mid = bool(res.ok and swinging and res.index0_changed)
    return Intake(False, rows, res, prev0, mid, snap_refused)
