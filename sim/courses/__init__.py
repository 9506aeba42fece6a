"""Built-in courses (paper §VII), each randomised by a seed within documented ranges.

| name              | what                                                                                 |
|-------------------|--------------------------------------------------------------------------------------|
| flat              | one 11 m × 2 m slab                                                                  |
| stepping-stones   | VII-A: 11 stones over 3 m, 0.30 m apart per footstep, at y = ±0.125 m, >= 3 cm      |
|                   | apart; per seed: centre ±1.5 cm (x) ±1 cm (y), size 0.28–0.34 × 0.19–0.21 m, yaw    |
|                   | ±0.10 rad, top height ±3 cm; pit floor 0.6 m below                                  |
| moving-stone      | VII-B: stepping stones where stone s5 shifts 8 cm sideways (sign by seed) 0.1 s after |
|                   | the swing onto it lifts off, over 0.1 s                                              |
| moving-stone-12   | as moving-stone with a 12 cm shift                                                   |
| narrow-path       | VII-C: a 3 m × 0.3 m beam between two platforms; per seed: lateral offset ±3 cm,      |
|                   | yaw ±0.02 rad                                                                        |
| stairs            | beyond the paper: 5 steps up, rises 5–10 cm, treads 0.30 m, then a landing            |

Every built-in course carries its own foothold list (one footstep per stone or tread), used by
`stepstone walk` when no vision runs. The random families (`RANDOM_FAMILIES`: random-stones, ...)
are in `sim.courses.random_families`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.side import alternate_side, other_side
from sim.course import Block, Course, Event

PIT_FLOOR_Z = -0.6
STONE_Y_M = 0.125  # [m] lateral offset of the stepping stones' centres
MIN_GAP_M = 0.03  # [m] plan-view gap between stones (the map separates >= 2-3 cm)


def _slab(
    bid: str, x0: float, x1: float, y: float, width: float, top: float = 0.0, depth: float = 0.1
) -> Block:
    return Block(bid, ((x0 + x1) / 2, y, top - depth / 2), (x1 - x0, width, depth))


def _obb_gap(a: Block, b: Block) -> float:
    """Lower bound of the planar gap between two yawed rectangles (separating axis test) [m]."""
    best = -math.inf
    ca, cb = a.corners_xy(), b.corners_xy()
    for blk in (a, b):
        for ang in (blk.yaw, blk.yaw + math.pi / 2):
            ax = np.array([math.cos(ang), math.sin(ang)])
            pa, pb = ca @ ax, cb @ ax
            best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return best


def _stones(
    seed: int, name: str, n: int = 11, spacing: float = 0.30
) -> tuple[list[Block], list[tuple]]:
    """Stones alternating left/right, one per footstep, `spacing` forward per footstep.

    Each stone is longer than the sole (0.28–0.34 m vs 0.22 m) and wider (0.19–0.21 m vs 0.13 m):
    the sole covers ~65 % of its width (paper VII-A: 50 % on theirs). Left and right stones are at
    y = ±0.125 (a 0.25 m step width) and stay >= 3 cm apart in plan view.
    """
    rng = np.random.default_rng(seed)
    blocks = [_slab("start", -0.6, 0.13, 0.0, 0.8)]
    footholds: list[tuple] = []
    x_first = 0.34
    for i in range(n):
        side = alternate_side(i)
        y_nom = STONE_Y_M if side == "left" else -STONE_Y_M
        for _attempt in range(500):
            cx = x_first + spacing * i + rng.uniform(-0.015, 0.015)
            cy = y_nom + rng.uniform(-0.01, 0.01)
            sx, sy = rng.uniform(0.28, 0.34), rng.uniform(0.19, 0.21)
            yaw = rng.uniform(-0.10, 0.10)
            top = rng.uniform(-0.03, 0.03)
            b = Block(f"s{i + 1}", (cx, cy, top - 0.05), (sx, sy, 0.1), yaw)
            if all(_obb_gap(b, o) >= MIN_GAP_M for o in blocks):
                break
        else:  # pragma: no cover - the ranges above always leave room
            raise RuntimeError("could not place stones")
        blocks.append(b)
        footholds.append((side, float(cx), float(cy), float(b.top_z), float(yaw)))
    x_end = x_first + spacing * (n - 1) + 0.22
    blocks.append(_slab("end", x_end, x_end + 0.9, 0.0, 0.8))
    # two footsteps onto the end platform, then feet together
    nxt = alternate_side(n)
    other = other_side(nxt)
    xf = x_end + SOLE_LENGTH_M / 2 + 0.03  # the sole 3 cm onto the end platform
    footholds.append((nxt, xf, 0.10 if nxt == "left" else -0.10, 0.0, 0.0))
    footholds.append((other, xf, 0.10 if other == "left" else -0.10, 0.0, 0.0))
    return blocks, footholds


def flat(seed: int = 0) -> Course:
    del seed  # nothing to randomise
    return Course(
        name="flat",
        blocks=(_slab("ground", -1.0, 10.0, 0.0, 2.0),),
        start=(0.0, 0.0, 0.0),
        goal=(3.0, 0.0),
        stride_m=0.3,
        step_time_s=0.5,
    )


def stepping_stones(seed: int = 0) -> Course:
    blocks, footholds = _stones(seed, "stepping-stones")
    return Course(
        name="stepping-stones",
        blocks=tuple(blocks),
        start=(0.0, 0.0, 0.0),
        goal=(footholds[-1][1] - 0.05, 0.0),
        floor_z=PIT_FLOOR_Z,
        stride_m=0.3,
        step_time_s=0.8,
        footholds=tuple(footholds),
    )


def _moving(seed: int, shift_m: float, name: str) -> Course:
    blocks, footholds = _stones(seed, name)
    rng = np.random.default_rng(seed + 7919)
    k = 5  # s5 (a left-foot stone); nothing random about which, to keep the event comparable across seeds
    sign = 1.0 if rng.random() < 0.5 else -1.0
    b = blocks[k]
    blocks[k] = Block(b.id, b.center, b.size, b.yaw, movable=True)
    ev = Event(
        "shift_block",
        b.id,
        (0.0, sign * shift_m, 0.0),
        delay_s=0.1,
        duration_s=0.1,
        swing_onto=b.id,
    )
    return Course(
        name=name,
        blocks=tuple(blocks),
        start=(0.0, 0.0, 0.0),
        goal=(footholds[-1][1] - 0.05, 0.0),
        floor_z=PIT_FLOOR_Z,
        events=(ev,),
        stride_m=0.3,
        step_time_s=0.8,
        footholds=tuple(footholds),
    )


def moving_stone(seed: int = 0) -> Course:
    return _moving(seed, 0.08, "moving-stone")


def moving_stone_12(seed: int = 0) -> Course:
    return _moving(seed, 0.12, "moving-stone-12")


def narrow_path(seed: int = 0) -> Course:
    rng = np.random.default_rng(seed)
    off = rng.uniform(-0.03, 0.03)
    yaw = rng.uniform(-0.02, 0.02)
    length, width, x0 = 3.0, 0.30, 0.13
    cx = x0 + length / 2
    beam = Block("beam", (cx, off, -0.05), (length, width, 0.1), yaw)
    start = _slab("start", -0.6, x0, 0.0, 0.8)
    end = _slab("end", x0 + length, x0 + length + 0.9, 0.0, 0.8)
    footholds = []
    half = 0.05  # feet nearly in line: centres 5 cm either side of the beam's axis
    i = 0
    while 0.25 * (i + 1) + SOLE_LENGTH_M / 2 < x0 + length - 0.01:
        along = 0.25 * (i + 1) - cx
        side = alternate_side(i)
        lat = half if side == "left" else -half
        px = cx + along * math.cos(yaw) - lat * math.sin(yaw)
        py = off + along * math.sin(yaw) + lat * math.cos(yaw)
        footholds.append((side, float(px), float(py), 0.0, float(yaw)))
        i += 1
    xf = x0 + length + 0.25
    nxt = alternate_side(i)
    other = other_side(nxt)
    footholds.append((nxt, xf, 0.10 if nxt == "left" else -0.10, 0.0, 0.0))
    footholds.append((other, xf, 0.10 if other == "left" else -0.10, 0.0, 0.0))
    return Course(
        name="narrow-path",
        blocks=(start, beam, end),
        start=(0.0, 0.0, 0.0),
        goal=(xf - 0.05, 0.0),
        floor_z=PIT_FLOOR_Z,
        stride_m=0.25,
        step_time_s=0.8,
        footholds=tuple(footholds),
    )


def stairs(seed: int = 0) -> Course:
    rng = np.random.default_rng(seed)
    blocks = [_slab("start", -0.6, 0.2, 0.0, 1.0, top=0.0, depth=0.4)]
    footholds = []
    top, x0, tread = 0.0, 0.2, 0.30
    for i in range(5):
        top += rng.uniform(0.05, 0.10)
        blocks.append(_slab(f"stair{i + 1}", x0, x0 + tread, 0.0, 1.0, top=top, depth=0.4 + top))
        side = alternate_side(i)
        footholds.append((side, x0 + tread / 2, 0.10 if side == "left" else -0.10, float(top), 0.0))
        x0 += tread
    blocks.append(_slab("landing", x0, x0 + 1.2, 0.0, 1.0, top=top, depth=0.4 + top))
    nxt = other_side(footholds[-1][0])
    other = other_side(nxt)
    footholds.append((nxt, x0 + 0.2, 0.10 if nxt == "left" else -0.10, top, 0.0))
    footholds.append((other, x0 + 0.2, 0.10 if other == "left" else -0.10, top, 0.0))
    return Course(
        name="stairs",
        blocks=tuple(blocks),
        start=(0.0, 0.0, 0.0),
        goal=(x0 + 0.15, 0.0),
        stride_m=0.3,
        step_time_s=0.8,
        footholds=tuple(footholds),
    )


BUILTIN: dict[str, Callable[[int], Course]] = {
    "flat": flat,
    "stepping-stones": stepping_stones,
    "moving-stone": moving_stone,
    "moving-stone-12": moving_stone_12,
    "narrow-path": narrow_path,
    "stairs": stairs,
}

# the random families (random-stones, ...; sim/courses/random_families.py, docs/courses.md)
from sim.courses.random_families import RANDOM_FAMILIES as RANDOM_FAMILIES  # noqa: E402


def footholds_from_geometry(
    course: Course, stride_m: float | None = None, margin_m: float = 0.03
) -> list[tuple]:
    """A foothold list for any course: the built-in list, or a greedy walk over the block tops.

    From the start stance, each next footstep (alternating, left first) goes to the block top point
    nearest to (previous same-side foothold + 2 * stride ahead), kept `margin_m` inside the top; stops
    two footsteps past the goal. Returns (side, x, y, z, yaw) tuples in world frame.
    """
    if course.footholds:
        return list(course.footholds)
    stride = stride_m or course.stride_m
    x0, y0, yaw0 = course.start
    half_w = course.step_width_m / 2
    ux, uy = math.cos(yaw0), math.sin(yaw0)
    out: list[tuple] = []
    pos = {
        "left": (x0 - half_w * uy, y0 + half_w * ux),
        "right": (x0 + half_w * uy, y0 - half_w * ux),
    }
    side = "left"
    reach = SOLE_LENGTH_M / 2 + margin_m
    for _ in range(200):
        px, py = pos[side]
        other = pos[other_side(side)]
        along = (other[0] - x0) * ux + (other[1] - y0) * uy + stride
        nx = x0 + along * ux - (half_w if side == "left" else -half_w) * uy
        ny = y0 + along * uy + (half_w if side == "left" else -half_w) * ux
        best = None
        for b in course.blocks:
            loc = b.to_local(np.array([[nx, ny]]))[0]
            hx = max(b.size[0] / 2 - reach, 0.0)
            hy = max(b.size[1] / 2 - (SOLE_WIDTH_M / 2 + margin_m), 0.0)
            q = np.array([np.clip(loc[0], -hx, hx), np.clip(loc[1], -hy, hy)])
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            wx, wy = b.center[0] + c * q[0] - s * q[1], b.center[1] + s * q[0] + c * q[1]
            d = math.hypot(wx - nx, wy - ny)
            progress = (wx - px) * ux + (wy - py) * uy
            if progress > 0.02 and (best is None or d < best[0]):
                best = (d, wx, wy, b.top_z, b.yaw if b.size[0] < 0.5 else yaw0)
        if best is None or best[0] > stride:
            break
        out.append((side, float(best[1]), float(best[2]), float(best[3]), float(best[4])))
        pos[side] = (best[1], best[2])
        mid_along = ((pos["left"][0] + pos["right"][0]) / 2 - x0) * ux + (
            (pos["left"][1] + pos["right"][1]) / 2 - y0
        ) * uy
        if mid_along > (course.goal[0] - x0) + 0.05 and len(out) >= 2:
            break
        side = other_side(side)
    return out
