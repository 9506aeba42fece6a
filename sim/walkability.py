"""Walkability proof of a course: a footstep search over sampled sole poses on the block tops.

A course is walkable when footsteps exist from the start stance (soles ±0.10 m either side of the
start midpoint, either foot first) to a double support on the end platform whose feet midpoint meets
the completion rule of INTERFACES.md §2 (past `goal.x`, within 0.5 m of `goal.y`), each footstep
alternating side and inside `WalkLimits` relative to the previous one. The rule is checked at every
touchdown, so no earlier touchdown may meet it.

Sole poses: on every block top a grid of sole centres (the whole sole inside the top with a 1 cm
margin, not under a higher block) at a few yaws around the block's own yaw and the walking line's
heading. Search: weighted A* over (pose, side) states, step cost 1 plus comfort terms (step width,
yaw change, height change, edge margin), heuristic = remaining progress along the walking line; the
candidate footsteps of an expansion come from a cKDTree ball query and are checked at once (numpy).

The proof is sound (a found path is re-checked step by step by `path_violations`, independently of
the search) but not complete: a layout whose only footsteps lie between the samples is called
unwalkable.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.geometry import wrap_angle
from robot.side import SIDE_OF_SIGN, SIDE_SIGN, other_side
from robot.sole import sole_corners
from sim.course import NOMINAL_STEP_WIDTH_M, Block, Course

Foothold = tuple[str, float, float, float, float]  # side, x, y, z, yaw


@dataclass(frozen=True)
class WalkLimits:
    """A footstep relative to the previous one, in that footstep's frame (= the planner's
    `vision_pc.reachability.ReachabilityConfig`; tests check they agree)."""

    dx_min_m: float = -0.15
    dx_max_m: float = 0.42
    lateral_min_m: float = 0.08  # dy toward the new foot's own side
    lateral_max_m: float = 0.37
    dyaw_max_rad: float = 0.40
    dz_max_m: float = 0.17
    distance_max_m: float = 0.47  # 3-D
    sole_clearance_m: float = 0.02  # between the two soles' rectangles
    sole_length_m: float = SOLE_LENGTH_M
    sole_width_m: float = SOLE_WIDTH_M


# the controller's own limits (= vision_pc's `StepLimits`, which the Step Data Buffer enforces;
# tests check they agree): a walk that goes on from a moved stone may need them
CONTROLLER_LIMITS = WalkLimits(
    dx_min_m=-0.25,
    dx_max_m=0.45,
    lateral_min_m=0.07,
    lateral_max_m=0.40,
    dyaw_max_rad=0.45,
    dz_max_m=0.20,
    distance_max_m=0.50,
    sole_clearance_m=0.01,
)


@dataclass(frozen=True)
class SearchConfig:
    """Sampling and search settings of the proof."""

    edge_margin_m: float = 0.02  # sole outline to the top's outline
    pitch_small_m: float = 0.025  # grid pitch along a top dimension below `large_m`
    pitch_large_m: float = 0.07
    large_m: float = 0.6
    yaw_pitch_rad: float = 0.07  # yaw samples on a stone
    corridor_m: float = 0.6  # with a walking line: poses at most this far from it
    goal_lateral_m: float = 0.5  # the completion rule's |y - goal.y| bound
    goal_margin_x_m: float = 0.02  # the final midpoint this far past goal.x
    goal_margin_y_m: float = 0.05  # and this far inside the lateral bound
    heuristic_weight: float = 4.0  # weighted A*: f = g + w * h
    max_expansions: int = 20000
    batch: int = 32  # at most this many open states expanded together (one numpy pass)
    nominal_lateral_m: float = NOMINAL_STEP_WIDTH_M
    comfort_margin_m: float = 0.04  # edge margins below this cost extra


@dataclass(frozen=True)
class Proof:
    """A found walk: footsteps after the start stance, and the block each one stands on."""

    footholds: tuple[Foothold, ...]
    blocks: tuple[str, ...]
    poses: int  # sole poses sampled
    expansions: int  # search states expanded


# ---------------------------------------------------------------------------------------------
# Geometry


def rect_gap(a_xy, a_yaw, a_half, b_xy, b_yaw, b_half) -> np.ndarray:
    """Separating-axis gap [m] of yawed rectangles (broadcast): <= 0 when they touch or overlap,
    else a lower bound of their plan-view distance. `*_half` = (half length, half width)."""
    a_xy, b_xy = np.asarray(a_xy, float), np.asarray(b_xy, float)
    a_yaw, b_yaw = np.asarray(a_yaw, float), np.asarray(b_yaw, float)
    ahx, ahy = np.asarray(a_half[0], float), np.asarray(a_half[1], float)
    bhx, bhy = np.asarray(b_half[0], float), np.asarray(b_half[1], float)
    d = b_xy - a_xy
    best = None
    for ang in (a_yaw, a_yaw + math.pi / 2, b_yaw, b_yaw + math.pi / 2):
        c, s = np.cos(ang), np.sin(ang)
        ea = ahx * np.abs(np.cos(a_yaw - ang)) + ahy * np.abs(np.sin(a_yaw - ang))
        eb = bhx * np.abs(np.cos(b_yaw - ang)) + bhy * np.abs(np.sin(b_yaw - ang))
        g = np.abs(d[..., 0] * c + d[..., 1] * s) - ea - eb
        best = g if best is None else np.maximum(best, g)
    return best


def _block_arrays(blocks: tuple[Block, ...] | list[Block]) -> dict[str, np.ndarray]:
    return {
        "xy": np.array([b.center[:2] for b in blocks], float),
        "yaw": np.array([b.yaw for b in blocks], float),
        "hx": np.array([b.size[0] / 2 for b in blocks], float),
        "hy": np.array([b.size[1] / 2 for b in blocks], float),
        "top": np.array([b.top_z for b in blocks], float),
    }


def block_gaps(blocks: tuple[Block, ...] | list[Block]) -> np.ndarray:
    """(n, n) plan-view gaps between the blocks' tops (`rect_gap`; the diagonal is -inf)."""
    a = _block_arrays(blocks)
    i, j = np.triu_indices(len(blocks), 1)
    g = rect_gap(
        a["xy"][i], a["yaw"][i], (a["hx"][i], a["hy"][i]),
        a["xy"][j], a["yaw"][j], (a["hx"][j], a["hy"][j]),
    )  # fmt: skip
    out = np.full((len(blocks), len(blocks)), -np.inf)
    out[i, j] = out[j, i] = g
    return out


def flush_violations(
    blocks: tuple[Block, ...] | list[Block], min_gap_m: float = 0.03, min_step_m: float = 0.03
) -> list[str]:
    """Pairs of blocks that meet flush: touching or overlapping in plan view with a height step
    below `min_step_m`, or apart by less than `min_gap_m`."""
    g = block_gaps(blocks)
    top = _block_arrays(blocks)["top"]
    out = []
    for i, j in zip(*np.triu_indices(len(blocks), 1), strict=True):
        dz = abs(top[i] - top[j])
        if g[i, j] <= 1e-9 and dz < min_step_m - 1e-9:
            out.append(f"{blocks[i].id}/{blocks[j].id}: touch with a {dz:.3f} m step")
        elif 1e-9 < g[i, j] < min_gap_m - 1e-9:
            out.append(f"{blocks[i].id}/{blocks[j].id}: {g[i, j]:.3f} m apart")
    return out


def max_x_in_bands(corners: np.ndarray, y_lo: float, y_hi: float) -> np.ndarray:
    """Per convex polygon of `corners` (B, K, 2): the largest x of its points with y_lo < y < y_hi
    (-inf if none): a vertex inside the band or an edge's crossing of its border."""
    x, y = corners[..., 0], corners[..., 1]
    best = np.where((y > y_lo) & (y < y_hi), x, -np.inf).max(axis=1)
    xq, yq = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    for yb in (y_lo, y_hi):
        cross = (y - yb) * (yq - yb) < 0
        t = np.where(cross, (yb - y) / np.where(cross, yq - y, 1.0), 0.0)
        best = np.maximum(best, np.where(cross, x + t * (xq - x), -np.inf).max(axis=1))
    return best


def goal_rule_violations(
    course: Course, end_block: str, x_margin_m: float = 0.05, y_band_m: float = 0.7
) -> list[str]:
    """Blocks other than `end_block` with a top point where the completion rule could hold: x >
    goal.x - `x_margin_m` and |y - goal.y| < `y_band_m`."""
    gx, gy = course.goal
    others = [b for b in course.blocks if b.id != end_block]
    if not others:
        return []
    mx = max_x_in_bands(np.array([b.corners_xy() for b in others]), gy - y_band_m, gy + y_band_m)
    return [
        f"{b.id}: top point at x={m:.3f} > goal.x - {x_margin_m}"
        for b, m in zip(others, mx, strict=True)
        if m > gx - x_margin_m
    ]


def start_stance(course: Course) -> tuple[Foothold, Foothold]:
    """The left and right soles of the start stance (±step_width/2 across the start yaw)."""
    x0, y0, yaw = course.start
    b = course.block_under(x0, y0)
    z = b.top_z if b is not None else 0.0
    h = course.step_width_m / 2
    return (
        ("left", x0 - h * math.sin(yaw), y0 + h * math.cos(yaw), z, yaw),
        ("right", x0 + h * math.sin(yaw), y0 - h * math.cos(yaw), z, yaw),
    )


def shifted(course: Course) -> Course:
    """The course with every `shift_block` event's block moved by its delta."""
    moved = {e.block: e.delta for e in course.events if e.type == "shift_block"}
    blocks = tuple(
        replace(b, center=tuple(c + d for c, d in zip(b.center, moved[b.id], strict=True)))
        if b.id in moved
        else b
        for b in course.blocks
    )
    return replace(course, blocks=blocks)


# ---------------------------------------------------------------------------------------------
# The walking line: progress and heading of any point


class _Line:
    """A polyline resampled every 2 cm: nearest point -> progress s [m] and heading [rad]."""

    def __init__(self, pts: np.ndarray):
        pts = np.asarray(pts, float)
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
        pts = pts[keep]
        seg = np.diff(pts, axis=0)
        length = np.linalg.norm(seg, axis=1)
        dense, s, head = [], [], []
        cum = 0.0
        for a, d, n in zip(pts[:-1], seg, length, strict=True):
            k = max(1, int(math.ceil(n / 0.02)))
            t = np.arange(k) / k
            dense.append(a + t[:, None] * d)
            s.append(cum + t * n)
            head.append(np.full(k, math.atan2(d[1], d[0])))
            cum += n
        dense.append(pts[-1:])
        s.append([cum])
        head.append([head[-1][-1]])
        from scipy.spatial import cKDTree  # here: importing scipy.spatial takes ~0.2 s

        self.pts, self.s, self.head = np.vstack(dense), np.concatenate(s), np.concatenate(head)
        self.tree = cKDTree(self.pts)

    def query(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(progress, heading, distance) of the line's point nearest to each of `xy` (N, 2)."""
        d, k = self.tree.query(np.asarray(xy, float).reshape(-1, 2))
        return self.s[k], self.head[k], d


# ---------------------------------------------------------------------------------------------
# Sole poses


def _fits(d: np.ndarray, hx: float, hy: float, hl: float, hw: float, margin: float) -> np.ndarray:
    """Whether a sole yawed `d` from a top's axes fits on it (half sizes hx, hy) with `margin`."""
    c, s = np.abs(np.cos(d)), np.abs(np.sin(d))
    return (hl * c + hw * s + margin <= hx + 1e-9) & (hl * s + hw * c + margin <= hy + 1e-9)


def _yaws(b: Block, heading: float, cfg: SearchConfig, lim: WalkLimits) -> np.ndarray:
    """Sole yaws tried on a top, around the walking line's heading and the top's axis nearest to
    it: on a platform the heading ±0.2; on a beam or tread that axis ±0.1, ±0.2 and the heading;
    on a stone every `yaw_pitch_rad` of the range where the sole fits (within ±0.5 of the heading),
    its own axis always (on a top barely longer than the sole only that one fits)."""
    axis = heading + (b.yaw - heading + math.pi / 4) % (math.pi / 2) - math.pi / 4
    long_x, long_y = b.size[0] >= cfg.large_m, b.size[1] >= cfg.large_m
    if long_x and long_y:
        cand = [heading, heading - 0.2, heading + 0.2]
    elif long_x or long_y:
        cand = [axis, heading, axis - 0.1, axis + 0.1, axis - 0.2, axis + 0.2]
    else:
        d = np.arange(-0.5, 0.5 + 1e-9, 0.01)
        ok = d[_fits(d + axis - b.yaw, b.size[0] / 2, b.size[1] / 2, lim.sole_length_m / 2,
                     lim.sole_width_m / 2, cfg.edge_margin_m)]  # fmt: skip
        lo = max(float(ok.min()) if ok.size else 0.0, heading - axis - 0.5)
        hi = min(float(ok.max()) if ok.size else 0.0, heading - axis + 0.5)
        n = max(int(math.ceil((hi - lo) / cfg.yaw_pitch_rad)), 0) + 1
        cand = [axis] + [axis + v for v in np.linspace(lo, hi, n)] if hi >= lo else [axis]
        cand.append(heading)
    out: list[float] = []
    for y in cand:
        if all(abs((y - o + math.pi) % (2 * math.pi) - math.pi) > 0.02 for o in out):
            out.append(float(y))
    return np.array(out)


def _grid(r: float, pitch: float) -> np.ndarray:
    """Samples of [-r, r] (both ends) at most `pitch` apart; the centre alone when r ~ 0."""
    if r < 1e-6:
        return np.zeros(1)
    return np.linspace(-r, r, int(math.ceil(2 * r / pitch)) + 1)


def sample_sole_poses(
    course: Course, line: _Line | None, cfg: SearchConfig, lim: WalkLimits
) -> dict[str, np.ndarray]:
    """Sole poses on every top: arrays x, y, z, yaw, blk (block index), margin (to the top's edge)."""
    ba = _block_arrays(course.blocks)
    hl, hw = lim.sole_length_m / 2, lim.sole_width_m / 2
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "y", "z", "yaw", "blk", "margin")}
    for k, b in enumerate(course.blocks):
        hx, hy = b.size[0] / 2, b.size[1] / 2
        heading = course.start[2] if line is None else float(line.query(b.center[:2])[1][0])
        px = cfg.pitch_large_m if b.size[0] >= cfg.large_m else cfg.pitch_small_m
        py = cfg.pitch_large_m if b.size[1] >= cfg.large_m else cfg.pitch_small_m
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        for yaw in _yaws(b, heading, cfg, lim):
            d = yaw - b.yaw
            ex = hl * abs(math.cos(d)) + hw * abs(math.sin(d)) + cfg.edge_margin_m
            ey = hl * abs(math.sin(d)) + hw * abs(math.cos(d)) + cfg.edge_margin_m
            if ex > hx + 1e-9 or ey > hy + 1e-9:
                continue
            lx, ly = np.meshgrid(_grid(hx - ex, px), _grid(hy - ey, py), indexing="ij")
            lx, ly = lx.ravel(), ly.ravel()
            cols["x"].append(b.center[0] + c * lx - s * ly)
            cols["y"].append(b.center[1] + s * lx + c * ly)
            cols["yaw"].append(np.full(lx.size, (yaw + math.pi) % (2 * math.pi) - math.pi))
            cols["blk"].append(np.full(lx.size, k))
            cols["margin"].append(
                np.minimum(hx - ex - np.abs(lx), hy - ey - np.abs(ly)) + cfg.edge_margin_m
            )
    p = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    p["blk"] = p["blk"].astype(np.intp)
    p["z"] = ba["top"][p["blk"]]
    keep = np.ones(p["x"].size, bool)
    if line is not None and p["x"].size:
        keep &= line.query(np.c_[p["x"], p["y"]])[2] <= cfg.corridor_m
    xy = np.c_[p["x"], p["y"]]
    reach = np.hypot(ba["hx"], ba["hy"]) + math.hypot(hl, hw) + cfg.edge_margin_m
    for k in range(len(course.blocks)):  # not under a higher block (the boxes reach down)
        near = np.flatnonzero(
            (ba["top"][k] > p["z"] + 1e-9) & (np.hypot(*(xy - ba["xy"][k]).T) < reach[k])
        )
        if near.size:
            half = (ba["hx"][k], ba["hy"][k])
            g = rect_gap(xy[near], p["yaw"][near], (hl, hw), ba["xy"][k], ba["yaw"][k], half)
            keep[near[g < cfg.edge_margin_m]] = False
    return {k: v[keep] for k, v in p.items()}


# ---------------------------------------------------------------------------------------------
# The search


def sole_gap(dx, dy, dyaw, length: float = SOLE_LENGTH_M, width: float = SOLE_WIDTH_M):
    """Separating-axis gap [m] between a sole at the origin and one at (dx, dy, dyaw)."""
    hl, hw = length / 2, width / 2
    c, s = np.abs(np.cos(dyaw)), np.abs(np.sin(dyaw))
    ex, ey = hl * c + hw * s, hl * s + hw * c  # each sole's extent on the other's axes
    cb, sb = np.cos(dyaw), np.sin(dyaw)
    return np.maximum(
        np.maximum(np.abs(dx) - hl - ex, np.abs(dy) - hw - ey),
        np.maximum(np.abs(cb * dx + sb * dy) - hl - ex, np.abs(-sb * dx + cb * dy) - hw - ey),
    )


def _step_ok(dx, dy, dyaw, dz, side_new, lim: WalkLimits) -> np.ndarray:
    """Whether steps (previous footstep's frame) are inside `lim` (vision_pc's `reachable`)."""
    lat = side_new * dy
    ok = (dx >= lim.dx_min_m) & (dx <= lim.dx_max_m)
    ok &= (lat >= lim.lateral_min_m) & (lat <= lim.lateral_max_m)
    ok &= np.abs(dyaw) <= lim.dyaw_max_rad
    ok &= np.abs(dz) <= lim.dz_max_m
    ok &= dx * dx + dy * dy + dz * dz <= lim.distance_max_m**2
    k = np.flatnonzero(ok)
    if k.size:
        gap = sole_gap(dx[k], dy[k], dyaw[k], lim.sole_length_m, lim.sole_width_m)
        ok[k] = gap >= lim.sole_clearance_m
    return ok


def _reach_ball(lim: WalkLimits) -> tuple[float, float, float]:
    """Centre (dx, lateral) and radius of a disc holding every allowed step's position."""
    cx = (lim.dx_min_m + lim.dx_max_m) / 2
    cl = (lim.lateral_min_m + lim.lateral_max_m) / 2
    return cx, cl, math.hypot(max(lim.dx_max_m - cx, cx - lim.dx_min_m), lim.lateral_max_m - cl)


class _Steps:
    """The allowed footsteps from sole poses, found with a cKDTree and numpy."""

    def __init__(self, p: dict[str, np.ndarray], lim: WalkLimits, cfg: SearchConfig):
        self.x, self.y, self.z, self.yaw = p["x"], p["y"], p["z"], p["yaw"]
        from scipy.spatial import cKDTree

        self.margin, self.lim, self.cfg = p["margin"], lim, cfg
        self.tree = cKDTree(np.c_[self.x, self.y])
        self.ball = _reach_ball(lim)

    def from_poses(
        self, i: np.ndarray, new: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Footsteps of a `new`-side foot (+1 left) from the other foot at poses `i`: (index into
        `i`, pose stepped to, cost) of every allowed one."""
        lim = self.lim
        c, s = np.cos(self.yaw[i]), np.sin(self.yaw[i])
        cx, cl, r = self.ball
        ctr = np.c_[self.x[i] + c * cx - s * new * cl, self.y[i] + s * cx + c * new * cl]
        lists = self.tree.query_ball_point(ctr, r + 1e-6, return_sorted=True)
        counts = np.fromiter((len(v) for v in lists), np.intp, len(lists))
        if counts.sum() == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0)
        j = np.fromiter(itertools.chain.from_iterable(lists), np.intp, int(counts.sum()))
        a = np.repeat(np.arange(i.size), counts)
        ia, c, s, nw = i[a], c[a], s[a], new[a]
        ex, ey, dz = self.x[j] - self.x[ia], self.y[j] - self.y[ia], self.z[j] - self.z[ia]
        dx, dy = c * ex + s * ey, -s * ex + c * ey
        lat = nw * dy
        ok = (dx >= lim.dx_min_m) & (dx <= lim.dx_max_m) & (np.abs(dz) <= lim.dz_max_m)
        ok &= (lat >= lim.lateral_min_m) & (lat <= lim.lateral_max_m)
        ok &= dx * dx + dy * dy + dz * dz <= lim.distance_max_m**2
        k = np.flatnonzero(ok)
        a, j, dx, dy, lat, dz = a[k], j[k], dx[k], dy[k], lat[k], dz[k]
        dyaw = (self.yaw[j] - self.yaw[i[a]] + math.pi) % (2 * math.pi) - math.pi
        ok = np.abs(dyaw) <= lim.dyaw_max_rad
        ok &= sole_gap(dx, dy, dyaw, lim.sole_length_m, lim.sole_width_m) >= lim.sole_clearance_m
        k = np.flatnonzero(ok)
        cost = _step_cost(lat[k], dyaw[k], dz[k], self.margin[j[k]], self.cfg)
        return a[k], j[k], cost


def prove_walkable(
    course: Course,
    line: np.ndarray | None = None,
    *,
    end_block: str | None = None,
    limits: WalkLimits = WalkLimits(),  # noqa: B008 - frozen
    cfg: SearchConfig = SearchConfig(),  # noqa: B008 - frozen
    stance: Foothold | None = None,
    first_block: str | None = None,
) -> Proof | None:
    """Search footsteps from the start stance to the goal on `end_block`; the path, or None.

    `line`: the walking line (K, 2) the course was drawn along (progress and headings); default the
    straight line from the start to the goal. `end_block`: the block the walk must end on; default
    the one under the goal. `stance`: walk on from this sole instead, the other foot stepping first,
    onto `first_block` if one is named (a walk that goes on from where a moved stone found it).
    """
    x0, y0, _ = course.start
    gx, gy = course.goal
    ln = _Line(np.array([[x0, y0], [gx, gy]]) if line is None else line)
    if end_block is None:
        under = course.block_under(gx, gy)
        end_block = under.id if under is not None else "end"
    end_k = next((k for k, b in enumerate(course.blocks) if b.id == end_block), -1)
    p = sample_sole_poses(course, ln if line is not None else None, cfg, limits)
    feet = start_stance(course) if stance is None else (stance, stance)
    for f in feet:  # the start stance's two soles are the last two poses
        under = course.block_under(*((x0, y0) if stance is None else f[1:3]))
        for key, v in zip(("x", "y", "z", "yaw"), f[1:], strict=True):
            p[key] = np.append(p[key], v)
        p["blk"] = np.append(p["blk"], course.blocks.index(under) if under else -1)
        p["margin"] = np.append(p["margin"], cfg.comfort_margin_m)
    n = p["x"].size
    s_node = ln.query(np.c_[p["x"], p["y"]])[0]
    s_goal = float(ln.query(np.array([[gx, gy]]))[0][0])
    h = cfg.heuristic_weight * np.maximum(s_goal - s_node, 0.0) / limits.dx_max_m
    on_end = p["blk"] == end_k
    steps = _Steps(p, limits, cfg)
    g = np.full(2 * n, np.inf)  # state 2 * pose + (1 if that foot is the left one)
    parent = np.full(2 * n, -1, np.intp)
    closed = np.zeros(2 * n, bool)
    heap = [(float(h[n - 2]), 2 * (n - 2) + 1), (float(h[n - 1]), 2 * (n - 1))]
    if stance is not None:  # state: the pose of the foot last placed, and whether it is the left
        heap = [heap[0] if stance[0] == "left" else heap[1]]
    g[[st for _, st in heap]] = 0.0
    first_k = next((k for k, b in enumerate(course.blocks) if b.id == first_block), -2)
    expansions = 0
    while heap and expansions < cfg.max_expansions:
        batch: list[int] = []  # the best open states, more at once the longer the search takes
        while heap and len(batch) < min(1 + expansions // 16, cfg.batch):
            st = heapq.heappop(heap)[1]
            if not closed[st]:
                closed[st] = True
                batch.append(st)
        if not batch:
            break
        expansions += len(batch)
        sts = np.array(batch)
        i, new = sts // 2, np.where(sts % 2 == 1, -1, 1)
        a, j, cost = steps.from_poses(i, new)
        if first_block is not None:  # from the stance, only onto `first_block`
            k = np.flatnonzero((i[a] < n - 2) | (p["blk"][j] == first_k))
            a, j, cost = a[k], j[k], cost[k]
        ia, nw = i[a], new[a]
        mx, my = (p["x"][ia] + p["x"][j]) / 2, (p["y"][ia] + p["y"][j]) / 2
        rule = (mx > gx) & (np.abs(my - gy) <= cfg.goal_lateral_m)
        done = rule & on_end[ia] & on_end[j] & (mx > gx + cfg.goal_margin_x_m)
        done &= np.abs(my - gy) <= cfg.goal_lateral_m - cfg.goal_margin_y_m
        if done.any():
            tot = np.where(done, g[sts[a]] + cost, np.inf)
            k = int(np.argmin(tot))
            last = 2 * int(j[k]) + (nw[k] > 0)
            parent[last] = sts[a[k]]
            proof = _proof(course, p, parent, last, n, expansions)
            bad = path_violations(
                course, proof.footholds, end_block, limits, cfg.edge_margin_m, stance=stance
            )
            if bad:  # the search and the independent check disagree: a bug, not a layout
                raise AssertionError(f"proved walk fails its check: {bad}")
            return proof
        keep = ~rule  # a touchdown meeting the rule elsewhere would end the walk there
        child = 2 * j[keep] + (nw[keep] > 0)
        gn = g[sts[a[keep]]] + cost[keep]
        par = sts[a[keep]]
        order = np.lexsort((gn, child))  # the cheapest way to each child
        child, gn, par = child[order], gn[order], par[order]
        first = np.r_[child[:1] >= 0, child[1:] != child[:-1]]
        child, gn, par = child[first], gn[first], par[first]
        better = (gn < g[child]) & ~closed[child]
        child, gn, par = child[better], gn[better], par[better]
        g[child] = gn
        parent[child] = par
        for item in zip((gn + h[child // 2]).tolist(), child.tolist(), strict=True):
            heapq.heappush(heap, item)
    return None


def _step_cost(lat, dyaw, dz, margin, cfg: SearchConfig) -> np.ndarray:
    """1 per footstep plus comfort terms: step width off nominal, yaw and height change, edges."""
    return (
        1.0
        + 0.3 * ((lat - cfg.nominal_lateral_m) / 0.1) ** 2
        + 0.5 * (dyaw / 0.4) ** 2
        + 0.5 * (dz / 0.17) ** 2
        + 0.5 * np.maximum(cfg.comfort_margin_m - margin, 0.0) / 0.03
    )


def _proof(course: Course, p, parent: np.ndarray, last: int, n: int, expansions: int) -> Proof:
    chain = []
    st = last
    while st >= 0 and st // 2 < n - 2:
        chain.append(st)
        st = int(parent[st])
    chain.reverse()
    feet = tuple(
        (
            SIDE_OF_SIGN[1 if c % 2 else -1],
            float(p["x"][c // 2]),
            float(p["y"][c // 2]),
            float(p["z"][c // 2]),
            float(p["yaw"][c // 2]),
        )
        for c in chain
    )
    blocks = tuple(course.blocks[int(p["blk"][c // 2])].id for c in chain)
    return Proof(feet, blocks, n - 2, expansions)


# ---------------------------------------------------------------------------------------------
# Checking a path (independent of the search)


def _on_top(course: Course, f: Foothold, margin: float) -> Block | None:
    """The block whose top holds the whole sole of `f` (with `margin`) at its height, with no higher
    block over the sole, or None."""
    _, x, y, z, yaw = f
    pts = sole_corners(x, y, yaw)
    half = (SOLE_LENGTH_M / 2, SOLE_WIDTH_M / 2)
    for b in course.blocks:
        if abs(b.top_z - z) < 1e-6 and b.contains_xy(pts, margin - 1e-9).all():
            over = [
                o
                for o in course.blocks
                if o.top_z > z + 1e-9
                and rect_gap((x, y), yaw, half, o.center[:2], o.yaw, (o.size[0] / 2, o.size[1] / 2))
                < margin - 1e-9
            ]
            return None if over else b
    return None


def path_violations(
    course: Course,
    footholds: tuple[Foothold, ...] | list[Foothold],
    end_block: str,
    limits: WalkLimits = WalkLimits(),  # noqa: B008 - frozen
    margin_m: float = 0.01,
    goal_lateral_m: float = 0.5,
    stance: Foothold | None = None,
) -> list[str]:
    """Why `footholds` (after the start stance, or after the sole `stance`) is not a walk of
    `course` ending on `end_block`: sides, limits, soles on tops, the completion rule only at the
    last touchdown (empty: it is)."""
    out: list[str] = []
    if not footholds:
        return ["no footsteps"]
    if stance is None:
        feet = {f[0]: f for f in start_stance(course)}
        prev = feet[other_side(footholds[0][0])]
    else:
        prev = stance
    gx, gy = course.goal
    for k, f in enumerate(footholds):
        if f[0] == prev[0]:
            out.append(f"footstep {k}: sides do not alternate")
        c, s = math.cos(prev[4]), math.sin(prev[4])
        ex, ey = f[1] - prev[1], f[2] - prev[2]
        dx, dy = c * ex + s * ey, -s * ex + c * ey
        dyaw, dz = float(wrap_angle(f[4] - prev[4])), f[3] - prev[3]
        if not _step_ok(np.r_[dx], np.r_[dy], np.r_[dyaw], np.r_[dz], SIDE_SIGN[f[0]], limits)[0]:
            out.append(
                f"footstep {k}: outside the limits (dx={dx:.3f}, dy={dy:.3f}, dyaw={dyaw:.3f}, dz={dz:.3f})"
            )
        b = _on_top(course, f, margin_m)
        if b is None:
            out.append(f"footstep {k}: sole not on a top with a {margin_m} m margin")
        mx, my = (f[1] + prev[1]) / 2, (f[2] + prev[2]) / 2
        rule = mx > gx and abs(my - gy) <= goal_lateral_m
        last = k == len(footholds) - 1
        if rule and not last:
            out.append(f"footstep {k}: completion rule met before the end")
        if last:
            pb = _on_top(course, prev, margin_m)
            if not rule:
                out.append("last footsteps: completion rule not met")
            if b is None or pb is None or b.id != end_block or pb.id != end_block:
                out.append(f"last footsteps: not both on {end_block!r}")
        prev = f
    return out
