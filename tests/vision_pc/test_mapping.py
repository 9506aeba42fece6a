"""Terrain mapping (paper §IV) against the course's ground truth, on rendered depth frames.

Reference: `ground_truth_map` of the course's block tops at the true base pose, restricted to what the
camera can see (cell centre in the image, in range and not occluded in the exact depth image).
Checks: every visible stone top is its own region; outlines within a tolerance of the true edges
(no steppable cell centre more than `tol` outside its top, every visible cell at least `tol` inside it
steppable); heights; steppable-cell precision / recall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import ndimage

from robot.geometry import rot_x, rot_y, rot_z
from robot.pinhole import Intrinsics
from sim.camera import CameraConfig, DepthCamera, standing_torso_pose
from sim.course import Block, Course, parse_course
from sim.courses import BUILTIN
from vision_pc.depth import project
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.mapping import MappingConfig, build_map, map_from_frame

RES = 0.01


# ---- evaluation ---------------------------------------------------------------------------------


@dataclass
class TopTruth:
    """A block top as a plane over a plan-view polygon (tilted tops included)."""

    corners_xy: np.ndarray  # (4, 2) world, counter-clockwise
    normal: np.ndarray  # unit, world
    point: np.ndarray  # a point on the top

    @classmethod
    def of(cls, b: Block) -> TopTruth:
        roll, pitch = b.tilt
        R = rot_z(b.yaw) @ rot_y(pitch) @ rot_x(roll)
        hx, hy, hz = (s / 2 for s in b.size)
        loc = np.array([[hx, hy, hz], [-hx, hy, hz], [-hx, -hy, hz], [hx, -hy, hz]])
        w = loc @ R.T + np.asarray(b.center)
        return cls(w[:, :2], R[:, 2], w.mean(axis=0))

    def z_at(self, xy: np.ndarray) -> np.ndarray:
        n, p = self.normal, self.point
        return p[2] - (n[0] * (xy[..., 0] - p[0]) + n[1] * (xy[..., 1] - p[1])) / n[2]

    def edge_distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed plan-view distance to the outline (positive inside) of a convex CCW polygon."""
        c = self.corners_xy
        d = np.full(xy.shape[:-1], np.inf)
        for k in range(4):
            a, b = c[k], c[(k + 1) % 4]
            e = (b - a) / np.linalg.norm(b - a)
            d = np.minimum(d, e[0] * (xy[..., 1] - a[1]) - e[1] * (xy[..., 0] - a[0]))
        return d


def top_groups(blocks: list[Block], touch_m: float = 0.002, dz_m: float = 0.002) -> list[int]:
    """Group index per block: untilted tops that touch at the same height are one surface (a stair
    tread flush with its landing, the narrow beam with its platforms) - no camera can split them."""
    tops = [TopTruth.of(b) for b in blocks]
    parent = list(range(len(blocks)))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i, a in enumerate(blocks):
        for j in range(i + 1, len(blocks)):
            b = blocks[j]
            if a.tilt != (0.0, 0.0) or b.tilt != (0.0, 0.0) or abs(a.top_z - b.top_z) > dz_m:
                continue
            # touching: a corner of one within touch_m of the other's outline
            if (
                tops[i].edge_distance(tops[j].corners_xy).max() > -touch_m
                or tops[j].edge_distance(tops[i].corners_xy).max() > -touch_m
            ):
                parent[find(j)] = find(i)
    roots = sorted({find(i) for i in range(len(blocks))})
    return [roots.index(find(i)) for i in range(len(blocks))]


def truth_map(
    blocks: list[Block], base_pose, cfg: MappingConfig
) -> tuple[np.ndarray, np.ndarray, list]:
    """(group, height) grids of the true tops in the map frame at `base_pose` (highest wins), and
    per group the list of its tops."""
    gt = ground_truth_map(blocks, base_pose, cfg.roi_x_m, cfg.roi_y_m, cfg.resolution_m)
    tops = [TopTruth.of(b) for b in blocks]
    group = top_groups(blocks)
    ii, jj = np.meshgrid(np.arange(gt.shape[0]), np.arange(gt.shape[1]), indexing="ij")
    xy = gt.cells_to_world(ii, jj)
    region = np.full(gt.shape, -1, np.int16)
    height = np.full(gt.shape, -np.inf)
    for k, t in enumerate(tops):
        inside = t.edge_distance(xy) >= 0
        z = t.z_at(xy)
        upd = inside & (z > height + 1e-9)
        region[upd] = group[k]
        height[upd] = z[upd]
    if not any(b.tilt != (0.0, 0.0) for b in blocks):  # same raster as the project's reference
        assert ((region >= 0) != (gt.region >= 0)).sum() <= max(region.shape)  # ties on an edge
    groups = [[tops[k] for k in range(len(blocks)) if group[k] == g] for g in range(max(group) + 1)]
    return region, np.where(region >= 0, height, np.nan), groups


def group_edge_distance(tops: list, xy: np.ndarray) -> np.ndarray:
    """Signed distance to the outline of a union of tops (exact inside, a bound outside)."""
    return np.max([t.edge_distance(xy) for t in tops], axis=0)


def visible_cells(
    region: np.ndarray,
    height: np.ndarray,
    gt_like: SteppableMap,
    frame,
    exact_depth: np.ndarray,
    tol_m: float = 0.01,
) -> np.ndarray:
    """True-top cells whose centre the camera sees: in the image, in range, not occluded."""
    ii, jj = np.nonzero(region >= 0)
    xy = gt_like.cells_to_world(ii, jj)
    pts = np.column_stack([xy, height[ii, jj]])
    u, v, z = project(pts, frame.intrinsics, frame.camera_pose_world_true)
    k = frame.intrinsics
    ui, vi = np.round(u).astype(int), np.round(v).astype(int)
    inimg = (z > 0.25) & (ui >= 0) & (ui < k.width) & (vi >= 0) & (vi < k.height)
    seen = np.zeros(ii.size, bool)
    d = exact_depth[np.clip(vi, 0, k.height - 1), np.clip(ui, 0, k.width - 1)]
    seen[inimg] = d[inimg] >= z[inimg] - tol_m
    out = np.zeros(region.shape, bool)
    out[ii[seen], jj[seen]] = True
    return out


@dataclass
class Score:
    precision: float
    recall: float
    max_height_err_m: float
    outward_err_m: float  # largest distance of a steppable cell centre outside its own top
    missed_inner_cells: int  # visible cells >= tol inside their top (and the view) left unlabelled
    merged: list  # regions that span several tops
    split: list  # visible tops covered by several regions
    unmatched: list  # visible tops without a region
    n_map: int
    n_truth: int


def score(
    m: SteppableMap,
    blocks: list[Block],
    frame,
    exact_depth: np.ndarray,
    cfg: MappingConfig,
    tol_m: float,
    min_top_cells: int = 150,
) -> Score:
    """Compare a map with the truth of `blocks` at the frame's true base pose (see module doc)."""
    region, height, tops = truth_map(blocks, frame.base_pose_world_true, cfg)
    ref = SteppableMap(
        cfg.resolution_m,
        frame.base_pose_world_true,
        cfg.roi_x_m[0],
        cfg.roi_y_m[0],
        region,
        height.astype(np.float32),
        np.zeros(region.shape, np.float32),
    )
    vis = visible_cells(region, height, ref, frame, exact_depth)
    assert m.shape == region.shape
    mr = m.region
    steppable = mr >= 0
    ii, jj = np.nonzero(steppable)
    xy = ref.cells_to_world(ii, jj)
    rid_of = mr[ii, jj]
    # match each map region to the top under most of its cells; it spans several tops when it holds
    # more than 5 cells more than tol inside another top
    match: dict[int, int] = {}
    merged = []
    for rid in np.unique(rid_of):
        sel = rid_of == rid
        under = region[ii[sel], jj[sel]]
        under = under[under >= 0]
        if under.size == 0:
            match[int(rid)] = -1
            continue
        cnt = np.bincount(under)
        k = int(np.argmax(cnt))
        match[int(rid)] = k
        others = [
            g
            for g in np.flatnonzero(cnt)
            if g != k and (group_edge_distance(tops[g], xy[sel]) > tol_m).sum() > 5
        ]
        if others:
            merged.append((int(rid), [k, *map(int, others)]))
    mapped_top = np.full(mr.shape, -1)
    for rid, k in match.items():
        mapped_top[mr == rid] = k
    tp = steppable & (mapped_top == region) & (region >= 0)
    precision = tp.sum() / max(steppable.sum(), 1)
    recall = (tp & vis).sum() / max(vis.sum(), 1)
    herr = np.abs(m.height[tp] - height[tp])
    # outward: every steppable cell centre within tol of its own top
    out_err = 0.0
    for rid, k in match.items():
        sel = rid_of == rid
        out_err = max(
            out_err, 1.0 if k < 0 else float(-group_edge_distance(tops[k], xy[sel]).min())
        )
    # inward: visible cells at least tol inside their top and inside the visible area must be on
    # their top's region (tops with at least min_top_cells in view: not a sliver at the ROI's edge)
    r = max(int(math.ceil(tol_m / cfg.resolution_m - 1e-9)), 1)
    inner_vis = ndimage.binary_erosion(vis, iterations=r, border_value=1)
    missed = 0
    for g in range(len(tops)):
        if int((vis & (region == g)).sum()) < min_top_cells:
            continue
        gi, gj = np.nonzero(inner_vis & (region == g))
        if gi.size:
            need = group_edge_distance(tops[g], ref.cells_to_world(gi, gj)) >= tol_m
            missed += int((need & ~tp[gi, gj]).sum())
    # one region per visible top
    split, unmatched = [], []
    for k in range(len(tops)):
        if int((vis & (region == k)).sum()) < min_top_cells:
            continue
        rids = [rid for rid, kk in match.items() if kk == k and (mr == rid).sum() >= 20]
        if not rids:
            unmatched.append(k)
        elif len(rids) > 1:
            split.append((k, rids))
    return Score(
        float(precision),
        float(recall),
        float(herr.max()) if herr.size else 0.0,
        out_err,
        missed,
        merged,
        split,
        unmatched,
        int(steppable.sum()),
        int(vis.sum()),
    )


def check(
    s: Score, *, precision: float, recall: float, tol_m: float, height_m: float | None, what: str
) -> None:
    msg = f"{what}: {s}"
    assert not s.merged and not s.split and not s.unmatched, msg
    assert s.precision >= precision and s.recall >= recall, msg
    assert s.outward_err_m <= tol_m and s.missed_inner_cells == 0, msg
    if height_m is not None:
        assert s.max_height_err_m <= height_m, msg


# ---- frames -------------------------------------------------------------------------------------


def course_poses(course: Course, n: int = 3) -> list[tuple[float, float, float, float]]:
    """The start stance and `n` stances along the course: (x, y, yaw, ground z) of the torso."""
    out = [(*course.start, 0.0)]
    fh = course.footholds
    if n <= 0:
        return out
    step = max(1, (len(fh) - 2) // n)
    for k in range(1, len(fh) - 1, step)[:n]:
        a, b = fh[k - 1], fh[k]
        out.append(((a[1] + b[1]) / 2, (a[2] + b[2]) / 2, 0.0, max(a[3], b[3])))
    return out


def frames(course: Course, poses, noisy: bool):
    """(frame, exact depth) per pose; the noisy camera's noise and VIO on (defaults)."""
    cam = DepthCamera(course, CameraConfig() if noisy else CameraConfig.ideal())
    exact = DepthCamera(course, CameraConfig.ideal()) if noisy else cam
    out = []
    for x, y, yaw, gz in poses:
        T = standing_torso_pose(x, y, yaw, gz)
        f = cam.render(T)
        out.append((f, exact.render_exact(f.camera_pose_world_true) if noisy else f.depth))
    cam.close()
    exact.close()
    return out


EXACT = MappingConfig.for_exact_depth()
NOISY = MappingConfig()
BUILTIN_TESTED = ["flat", "stepping-stones", "moving-stone", "narrow-path", "stairs"]


# ---- acceptance -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTIN_TESTED)
def test_builtin_courses_exact_depth(name):
    """Noise-free frames at the start and along the course: regions, 1 cm outlines, 5 mm heights,
    precision >= 0.99, recall >= 0.95."""
    course = BUILTIN[name](0)
    for f, ed in frames(course, course_poses(course), noisy=False):
        m = map_from_frame(f, EXACT)
        s = score(m, list(course.blocks), f, ed, EXACT, 0.01)
        check(
            s,
            precision=0.99,
            recall=0.95,
            tol_m=0.01,
            height_m=0.005,
            what=f"{name} at {f.base_pose_world_true}",
        )


@pytest.mark.parametrize("name", BUILTIN_TESTED)
def test_builtin_courses_with_noise(name):
    """Depth noise, flying pixels, dropouts and VIO error on: precision >= 0.98, recall >= 0.9,
    outlines within 2 cm."""
    course = BUILTIN[name](1)
    for f, ed in frames(course, course_poses(course), noisy=True):
        m = map_from_frame(f, NOISY)
        s = score(m, list(course.blocks), f, ed, NOISY, 0.02)
        check(
            s,
            precision=0.98,
            recall=0.9,
            tol_m=0.02,
            height_m=None,
            what=f"{name} at {f.base_pose_world_true}",
        )


def _obb_gap(a: Block, b: Block) -> float:
    """Plan-view gap between two yawed rectangles (separating axes) [m], negative if they overlap."""
    best = -math.inf
    ca, cb = a.corners_xy(), b.corners_xy()
    for blk in (a, b):
        for ang in (blk.yaw, blk.yaw + math.pi / 2):
            ax = np.array([math.cos(ang), math.sin(ang)])
            pa, pb = ca @ ax, cb @ ax
            best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return best


def random_stones(seed: int, n: int = 12, min_gap_m: float = 0.03, tilt_deg: float = 0.0) -> Course:
    """A start slab and `n` random stones 2 m ahead: sizes 0.15-0.35 m, yaw +-0.5 rad, tops
    +-0.10 m, optionally tilted (normal up to `tilt_deg` from vertical), at least `min_gap_m` apart in
    plan view, over a pit."""
    rng = np.random.default_rng(seed)
    blocks = [{"id": "start", "center": [-0.235, 0.0, -0.05], "size": [0.73, 0.8, 0.1]}]
    placed = [Block("start", (-0.235, 0.0, -0.05), (0.73, 0.8, 0.1))]
    while len(placed) < n + 1:
        cx, cy = rng.uniform(0.25, 2.1), rng.uniform(-0.55, 0.55)
        sx, sy = rng.uniform(0.15, 0.35), rng.uniform(0.15, 0.35)
        yaw, top = rng.uniform(-0.5, 0.5), rng.uniform(-0.10, 0.10)
        tilt = (
            tuple(math.radians(v) for v in rng.uniform(-tilt_deg, tilt_deg, 2))
            if tilt_deg
            else (0.0, 0.0)
        )
        if math.degrees(math.acos(math.cos(tilt[0]) * math.cos(tilt[1]))) > tilt_deg:
            continue  # the top's normal is at most tilt_deg from vertical
        b = Block(f"r{len(placed)}", (cx, cy, top - 0.1), (sx, sy, 0.2), yaw, tilt=tilt)
        # tilted tops rise up to half a diagonal * tan(tilt) above the centre: keep the gap in 3D
        if all(_obb_gap(b, o) >= min_gap_m + (0.04 if tilt_deg else 0.0) for o in placed):
            placed.append(b)
            d = {"id": b.id, "center": list(b.center), "size": list(b.size), "yaw": yaw}
            if tilt_deg:
                d["tilt"] = list(tilt)
            blocks.append(d)
    doc = {
        "name": f"random-{seed}",
        "floor_z": -0.6,
        "start": {"x": 0.0, "y": 0.0},
        "goal": {"x": 2.0},
        "blocks": blocks,
    }
    return parse_course(doc, allow_tilt=bool(tilt_deg))


@pytest.mark.parametrize("seed", range(4))
def test_random_stone_layouts_exact_depth(seed):
    """Random stones >= 3 cm apart (the smallest gap resolved at 2 m, see segmentation), tops within
    +-10 cm, seen from the start and from 0.3 m further with a small yaw."""
    course = random_stones(seed)
    poses = [(0.0, 0.0, 0.0, 0.0), (0.3, 0.05, 0.15, 0.0)]
    for f, ed in frames(course, poses, noisy=False):
        m = map_from_frame(f, EXACT)
        s = score(m, list(course.blocks), f, ed, EXACT, 0.01)
        check(
            s,
            precision=0.99,
            recall=0.95,
            tol_m=0.01,
            height_m=0.005,
            what=f"seed {seed} at {f.base_pose_world_true}",
        )


@pytest.mark.parametrize("seed", range(2))
def test_random_stone_layouts_with_noise(seed):
    course = random_stones(100 + seed)
    for f, ed in frames(course, [(0.0, 0.0, 0.0, 0.0)], noisy=True):
        m = map_from_frame(f, NOISY)
        s = score(m, list(course.blocks), f, ed, NOISY, 0.02)
        check(s, precision=0.98, recall=0.9, tol_m=0.02, height_m=None, what=f"seed {100 + seed}")


@pytest.mark.parametrize("seed", range(2))
def test_tilted_tops_up_to_15_deg(seed):
    """Beyond the paper: tops tilted up to 15 deg are planes of their own, heights on the tilt."""
    course = random_stones(200 + seed, n=8, tilt_deg=15.0)
    assert max(max(abs(t) for t in b.tilt) for b in course.blocks) > math.radians(8)
    for f, ed in frames(course, [(0.0, 0.0, 0.0, 0.0)], noisy=False):
        m = map_from_frame(f, EXACT)
        s = score(m, list(course.blocks), f, ed, EXACT, 0.01)
        check(
            s,
            precision=0.99,
            recall=0.95,
            tol_m=0.01,
            height_m=0.005,
            what=f"tilted seed {200 + seed}",
        )
        tilts = [math.degrees(math.acos(min(r.normal[2], 1.0))) for r in m.regions]
        assert max(tilts) > 8.0, tilts


def test_narrow_path_at_half_centimetre():
    """0.5 cm grid (the narrow path): same accuracy bounds."""
    cfg = MappingConfig.for_exact_depth(resolution_m=0.005)
    course = BUILTIN["narrow-path"](0)
    for f, ed in frames(course, course_poses(course, 2), noisy=False):
        m = map_from_frame(f, cfg)
        assert m.shape == (200, 400) and m.resolution_m == 0.005
        s = score(m, list(course.blocks), f, ed, cfg, 0.01, min_top_cells=600)
        check(
            s,
            precision=0.99,
            recall=0.95,
            tol_m=0.01,
            height_m=0.005,
            what=f"0.5 cm at {f.base_pose_world_true}",
        )


def _moving_course_clear_of_neighbours() -> tuple[Course, Block, Block]:
    """The first moving-stone seed whose shifted stone stays clear of the others (>= 1.5 cm)."""
    for seed in range(20):
        course = BUILTIN["moving-stone"](seed)
        ev = course.events[0]
        b = course.block(ev.block)
        moved = Block(
            b.id, tuple(c + d for c, d in zip(b.center, ev.delta, strict=True)), b.size, b.yaw
        )
        if all(_obb_gap(moved, o) >= 0.015 for o in course.blocks if o.id != b.id):
            return course, b, moved
    raise AssertionError("no moving-stone seed with a clear shift")


def test_moved_stone_appears_moved_in_next_frame():
    """moving-stone: the stone shifted 8 cm sideways between two frames moves in the second map."""
    course, before, after = _moving_course_clear_of_neighbours()
    delta = np.subtract(after.center, before.center)[:2]
    assert np.linalg.norm(delta) == pytest.approx(0.08)
    cam = DepthCamera(course, CameraConfig.ideal())
    T = standing_torso_pose(before.center[0] - 0.75, 0.0, 0.0)
    f1 = cam.render(T)
    cam.set_block_pose(before.id, after.center)
    f2 = cam.render(T)
    cam.close()
    m1, m2 = map_from_frame(f1, EXACT), map_from_frame(f2, EXACT)

    def region_on(m: SteppableMap, b: Block) -> np.ndarray:
        """Cells (world xy) of the region under most of the block's top."""
        ii, jj = np.nonzero(m.region >= 0)
        xy = m.cells_to_world(ii, jj)
        on = b.contains_xy(xy, margin=0.02)
        rid = np.bincount(m.region[ii[on], jj[on]]).argmax()
        return xy[m.region[ii, jj] == rid]

    c1, c2 = region_on(m1, before).mean(axis=0), region_on(m2, after).mean(axis=0)
    assert np.linalg.norm((c2 - c1) - delta) < 0.01, (c1, c2)
    # where the stone was and no longer is, the second map has nothing to stand on
    ii, jj = np.nonzero(m2.region >= 0)
    xy = m2.cells_to_world(ii, jj)
    vacated = before.contains_xy(xy, margin=0.01) & ~after.contains_xy(xy, margin=-0.01)
    assert not vacated.any()
    ii, jj = np.nonzero(m1.region >= 0)
    assert before.contains_xy(m1.cells_to_world(ii, jj), margin=0.01).sum() > 200


# ---- walking height: the pit floor under the slabs ------------------------------------------


@pytest.mark.parametrize(
    "camera_z_m, window_m",
    [
        (0.795, None),  # the closed-loop frame where every plan on s4 failed (seed 0, t = 2.86 s)
        (0.745, (-1.35, -0.20)),  # a window that reaches the floor: the floor still cuts nothing
    ],
)
def test_walking_height_frame_keeps_stone_whole(camera_z_m, window_m):
    """Stepping stones seed 0 from the torso pose of a failed closed-loop plan, noise on (fixed
    seed). Rays through the gap before s4 see the pit floor under the slab, 0.6 m below its top in
    its cells; kept by the crop (camera below 0.80 m) they made those cells two-surface cells and cut
    notches 3-4 cm deep into both long edges of s4, so the validity test rejected every pose on it.
    Now a sole at s4's centre is valid and no cell more than 1 cm inside s4 is off its region."""
    course = BUILTIN["stepping-stones"](0)
    s4 = next(b for b in course.blocks if b.id == "s4")
    cam_cfg = CameraConfig()
    torso_z = camera_z_m - cam_cfg.mount_offset_m[2]
    with DepthCamera(course, cam_cfg) as cam:
        f = cam.render(standing_torso_pose(0.628, -0.069, 0.041, 0.0, height_m=torso_z))
    assert f.camera_pose_world_true[2, 3] == pytest.approx(camera_z_m, abs=1e-6)
    cfg = NOISY if window_m is None else MappingConfig(height_window_m=window_m)
    m = map_from_frame(f, cfg)
    from vision_pc.safety import validity_test

    ok, rid, _ = validity_test(
        m, np.array([s4.center[0]]), np.array([s4.center[1]]), np.array([s4.yaw])
    )
    assert ok[0], "a sole at s4's centre is not a valid footstep"
    ii, jj = np.nonzero(np.ones(m.shape, bool))
    xy = m.cells_to_world(ii, jj)
    deep = s4.contains_xy(xy) & (s4.edge_distance_xy(xy) > 0.01)
    off = deep & (m.region[ii, jj] != rid[0])
    assert not off.any(), f"notch cells > 1 cm inside s4: {np.round(xy[off], 3).tolist()}"


# ---- bad frames ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def good():
    """A noise-free frame of the stepping stones from the start."""
    with DepthCamera(BUILTIN["stepping-stones"](0), CameraConfig.ideal()) as cam:
        return cam.render(standing_torso_pose(0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    "case",
    [
        "nan",
        "zero",
        "inf",
        "empty_roi",
        "shape",
        "pose_nan",
        "pose_bad_rot",
        "base_nan",
        "not_array",
        "bad_intrinsics",
        "pit_only",
    ],
)
def test_bad_frames_give_an_empty_map_with_a_reason(case, good):
    f = good
    depth, K, T, base = f.depth.copy(), f.intrinsics, f.camera_pose_world.copy(), f.base_pose_world
    if case == "nan":
        depth[:] = np.nan
    elif case == "zero":
        depth[:] = 0.0
    elif case == "inf":
        depth[:] = np.inf
    elif case == "empty_roi":
        T = T.copy()
        T[:3, 3] += [10.0, 0.0, 0.0]  # the points land 10 m ahead of the base: nothing in the ROI
    elif case == "shape":
        depth = depth[:, :-1]
    elif case == "pose_nan":
        T[0, 0] = np.nan
    elif case == "pose_bad_rot":
        T[:3, :3] *= 2.0
    elif case == "base_nan":
        base = (np.nan, 0.0, 0.0)
    elif case == "not_array":
        depth = "depth"
    elif case == "bad_intrinsics":
        K = Intrinsics(K.width, K.height, -1.0, K.fy, K.cx, K.cy)
    elif case == "pit_only":
        depth = np.where(depth > 0, 5.0 - 1e-3, 0.0).astype(np.float32)  # everything far below
    m = build_map(depth, K, T, base, EXACT, frame_seq=7, stamp_ns=11)
    assert isinstance(m, SteppableMap) and m.is_empty
    assert isinstance(m.reason, str) and m.reason, case
    assert m.frame_seq == 7 and m.stamp_ns == 11
    rid, h, _ = m.query(np.array([[0.5, 0.0]]))
    assert rid[0] == -1 and np.isnan(h[0])


def test_good_frame_is_not_empty_and_has_stage_timings(good):
    f = good
    m = map_from_frame(f, EXACT)
    assert not m.is_empty and m.reason is None and m.frame_seq == f.seq
    assert {"points", "segment", "labels", "raster", "map", "total"} <= set(m.timings_ms)
    assert all(math.isfinite(v) and v >= 0.0 for v in m.timings_ms.values())
    assert m.shape == EXACT.grid_shape() == (100, 200)


def test_depth_in_whole_millimetres_as_on_the_bus():
    """DepthFrame carries uint16 mm: the exact-depth settings hold with that quantisation."""
    course = BUILTIN["stepping-stones"](0)
    for f, ed in frames(course, course_poses(course, 1), noisy=False):
        q = np.round(f.depth * 1000.0) / 1000.0
        m = build_map(q, f.intrinsics, f.camera_pose_world, f.base_pose_world, EXACT)
        s = score(m, list(course.blocks), f, ed, EXACT, 0.01)
        check(s, precision=0.99, recall=0.95, tol_m=0.01, height_m=0.005, what="mm depth")


def test_config_loads_from_toml():
    from shared.config import load

    cfg = load(
        MappingConfig,
        "resolution_m = 0.005\nroi_x_m = [0.0, 1.5]\n[segmentation]\nmax_tilt_deg = 15.0\n",
    )
    assert (
        cfg.resolution_m == 0.005
        and cfg.roi_x_m == (0.0, 1.5)
        and cfg.segmentation.max_tilt_deg == 15.0
    )
    assert cfg.grid_shape() == (200, 300)
