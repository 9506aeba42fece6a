"""ValidityTest and the Eq. 2 safety score (paper §V, Fig. 4-a/c): reference values, properties,
and the planner's batched fast path against the plain implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.course import Block
from vision_pc.grid import ground_truth_map
from vision_pc.planner_bench import random_stones
from vision_pc.safety import (
    FootprintEvaluator,
    SafetyConfig,
    cover_layout,
    safety_point_layout,
    safety_score,
    validity_test,
)

CFG = SafetyConfig()


def slab(bid, cx, cy, sx, sy, top=0.0, yaw=0.0):
    return Block(bid, (cx, cy, top - 0.05), (sx, sy, 0.1), yaw)


def cells_under(grid, x, y, yaw, grow):
    """Region ids of every map cell whose centre lies in the sole grown by `grow` (dense reference)."""
    ii, jj = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
    xy = grid.cells_to_world(ii, jj)
    c, s = math.cos(yaw), math.sin(yaw)
    d = xy - [x, y]
    u, v = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    inside = (np.abs(u) <= CFG.sole_length_m / 2 + grow) & (
        np.abs(v) <= CFG.sole_width_m / 2 + grow
    )
    return grid.region[inside]


def test_cover_discs_cover_the_inflated_sole():
    pts, radius = cover_layout(CFG)
    a, b = CFG.sole_length_m / 2 + CFG.inflation_m, CFG.sole_width_m / 2 + CFG.inflation_m
    u, v = np.meshgrid(np.linspace(-a, a, 80), np.linspace(-b, b, 50))
    q = np.stack([u.ravel(), v.ravel()], -1)
    dist = np.sqrt(((q[:, None] - pts[None]) ** 2).sum(-1)).min(1)
    assert dist.max() <= radius + 1e-12


def test_test_points_and_weights():
    pts, w = safety_point_layout(CFG)
    assert np.allclose(pts[0], 0) and w.sum() == pytest.approx(1.0)
    r = np.hypot(pts[:, 0], pts[:, 1])
    order = np.argsort(r)
    assert np.all(np.diff(w[order]) <= 1e-12)  # RBF: weights fall with the distance from the centre
    # every ring point is outside the sole
    ring = pts[1:]
    assert np.all(
        (np.abs(ring[:, 0]) > CFG.sole_length_m / 2) | (np.abs(ring[:, 1]) > CFG.sole_width_m / 2)
    )


def test_validity_reference_cases():
    g = ground_truth_map(
        [
            slab("big", 0.5, 0.0, 1.0, 0.8),
            slab("a", 1.3, 0.0, 0.30, 0.30, 0.02),
            slab("b", 1.615, 0.0, 0.30, 0.30, 0.02),
            slab("tight", 1.1, 0.35, 0.23, 0.14),
        ],
        (0, 0, 0),
        (0.0, 2.0),
        (-0.5, 0.5),
    )
    ok, rid, z = validity_test(g, [0.5, 1.3, 1.3], [0.0, 0.0, 0.0], [0.0, 0.3, 0.0])
    assert ok.tolist() == [True, True, True] and rid.tolist() == [0, 1, 1]
    assert z.tolist() == pytest.approx([0.0, 0.02, 0.02])
    # straddling the 1.5 cm gap between a and b, half off the big slab, on a stone just sole-sized,
    # off the map
    ok, rid, z = validity_test(
        g, [1.46, 0.95, 1.1, 2.1], [0.0, 0.0, 0.35, 0.0], [0.0, 0.0, 0.0, 0.0]
    )
    assert not ok.any() and (rid == -1).all() and np.isnan(z).all()


def test_safety_score_reference_cases():
    g = ground_truth_map(
        [slab("big", 0.5, 0.0, 1.0, 0.8), slab("stone", 1.4, 0.0, 0.30, 0.26)],
        (0, 0, 0),
        (0.0, 2.0),
        (-0.5, 0.5),
    )
    assert safety_score(g, [0.5], [0.0], [0.0], [0])[0] == pytest.approx(1.0)
    # across the stone (0.26 m wide): the score falls steadily away from the centre line
    ys = np.arange(0.0, 0.041, 0.01)
    ok, rid, _ = validity_test(g, np.full(5, 1.4), ys, np.zeros(5))
    assert ok.all()
    sc = safety_score(g, np.full(5, 1.4), ys, np.zeros(5), rid)
    assert np.all(np.diff(sc) < 0) and np.all((0 < sc) & (sc < 1))
    # along it (0.30 m for a 0.22 m sole): the centre is the best place (with the paper's plain 0/1
    # indicator it would be the worst: both outer rings are off the stone only when centred)
    xs = 1.4 + np.arange(-0.02, 0.0201, 0.0025)
    for cfg, centre_best in ((SafetyConfig(), True), (SafetyConfig(grade_distance_m=0.0), False)):
        ok, rid, _ = validity_test(g, xs, np.zeros_like(xs), np.zeros_like(xs), cfg)
        assert ok.all()
        sc = safety_score(g, xs, np.zeros_like(xs), np.zeros_like(xs), rid, cfg)
        assert (sc[8] >= sc.max() - 1e-12) == centre_best
    sc = safety_score(g, xs, np.zeros_like(xs), np.zeros_like(xs), rid)
    assert np.all(sc[8] > sc[[2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 14]])
    assert safety_score(g, [1.4], [0.0], [0.0], [0])[0] == 0.0  # not its plane: no score


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.13, -0.07, 0.35)])
def test_valid_footprints_lie_on_one_plane_cell_by_cell(pose):
    """Every cell whose centre is under the inflated sole of a valid footstep is of its region."""
    g = ground_truth_map(random_stones(4), pose, (-0.5, 1.7), (-0.6, 0.6))
    rng = np.random.default_rng(2)
    n = 4000
    x, y, yaw = rng.uniform(-0.3, 1.7, n), rng.uniform(-0.4, 0.4, n), rng.uniform(-0.8, 0.8, n)
    ok, rid, z = validity_test(g, x, y, yaw)
    assert ok.sum() > 100
    for k in np.flatnonzero(ok)[:150]:
        under = cells_under(g, x[k], y[k], yaw[k], CFG.inflation_m)
        assert under.size > 0 and (under == rid[k]).all()
        assert z[k] == pytest.approx(float(g.height_at(np.array([x[k], y[k]]))))


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.2, 0.1, -0.4)])
def test_fast_path_equals_the_plain_implementation(pose):
    g = ground_truth_map(random_stones(7), pose, (-0.5, 1.7), (-0.6, 0.6))
    ev = FootprintEvaluator(g, CFG)
    rng = np.random.default_rng(3)
    n = 20000
    x, y, yaw = rng.uniform(-0.9, 2.1, n), rng.uniform(-0.9, 0.9, n), rng.uniform(-3, 3, n)
    rid, ed, h = ev.centre(x, y)
    qr, qh, qe = g.query(np.stack([x, y], -1))
    assert (rid == qr).all() and np.allclose(ed, qe) and np.allclose(h, qh, equal_nan=True)
    ok, score = ev.footprints(x, y, yaw, rid)
    ok_ref, rid_ref, _ = validity_test(g, x, y, yaw)
    assert (ok == ok_ref).all() and ok.sum() > 300
    np.testing.assert_allclose(
        score[ok], safety_score(g, x[ok], y[ok], yaw[ok], rid_ref[ok]), atol=1e-12
    )
    lab, hh = ev.centre_region(x, y, 0.07)
    assert ((lab >= 0) == ((qr >= 0) & (qe >= 0.07))).all()


def test_config_is_checked():
    with pytest.raises(ValueError):
        SafetyConfig(cover_nx=0)
    with pytest.raises(ValueError):
        SafetyConfig(ring_margins_m=(0.02, -0.01))
