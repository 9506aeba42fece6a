"""The referee: what the simulator's ground truth says of a run's landings (for the summary only;
the robot's software never reads it)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from robot.sole import sole_corners
from sim.course import Block

SUPPORT_DZ_M = 0.01  # [m] a top this close to a landed sole's height holds what of it lies on it


def landing_held(
    block_id: str | None,
    edge_margin_m: float | None,
    landed: Sequence[float],
    blocks: Iterable[Block],
) -> bool:
    """Whether a landed sole (x, y, z, yaw) stands: on the block under its centre with the whole
    sole (`edge_margin_m` >= 0), or with the rest of it on other tops at its height (a sole across
    two tops that meet flush at one height, as at the built-in narrow path's ends, stands)."""
    if block_id is None:
        return False
    if edge_margin_m is None or edge_margin_m >= 0:
        return True
    x, y, z, yaw = landed
    tops = [b for b in blocks if abs(b.top_z - z) <= SUPPORT_DZ_M]
    return all(any(b.contains_xy(c[None])[0] for b in tops) for c in sole_corners(x, y, yaw))


def steps_off_block(steps: Iterable, blocks: Sequence[Block]) -> list[int]:
    """The indices of the landings (objects with `index`, `block`, `edge_margin_m`, `landed`) that
    do not stand (`landing_held`)."""
    return [s.index for s in steps if not landing_held(s.block, s.edge_margin_m, s.landed, blocks)]
