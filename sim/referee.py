"""The referee: what the simulator's ground truth says of a run's landings (for the summary only;
the robot's software never reads it). `Referee` measures each landing in the world for the motion
loop's step records (`motion_pc.backend.LandingReferee`); `steps_off_block` judges them."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from robot.sole import sole_corners
from sim.course import Block
from sim.world import World

SUPPORT_DZ_M = 0.01  # [m] a top this close to a landed sole's height holds what of it lies on it


@dataclass(frozen=True)
class Landing:
    """A sole's measured pose and its block (INTERFACES.md §3 `steps`)."""

    side: str
    pose: tuple[float, float, float, float]  # x, y, z (sole bottom), yaw
    block: str | None  # block under the sole centre
    edge_margin_m: float | None  # sole outline to its block top's edge, negative = overhang


class Referee:
    """Ground truth of `world`'s landings, and what the run summary says of the robot from it."""

    def __init__(self, world: World):
        self.world = world

    @property
    def fall_reason(self) -> str | None:
        """Why the world judged the robot fallen (None while it stands)."""
        return self.world.fall_reason

    def blocks_now(self) -> list[Block]:
        """The course's blocks where they are now (a moved stone included)."""
        return self.world.blocks_now()

    def soles(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Both soles' poses (x, y, z, yaw), left then right."""
        return self.world.sole_pose("left"), self.world.sole_pose("right")

    def landing(self, side: str) -> Landing:
        """The `side` sole's pose now, the block under its centre and its edge margin."""
        w = self.world
        x, y, z, yaw = w.sole_pose(side)
        b = w.block_under(x, y)
        margin = None
        if b is not None:
            margin = float(b.edge_distance_xy(sole_corners(x, y, yaw)).min())
        return Landing(side, (x, y, z, yaw), None if b is None else b.id, margin)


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
