"""Segmentation stage alone, on synthetic point sets with known planes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision_pc.segmentation import (
    SegmentationConfig,
    fill_gaps,
    fit_plane,
    height_grid,
    label_components,
    segment_planes,
)

RES = 0.01
CFG = SegmentationConfig()


def sample_top(x0, x1, y0, y1, z_of, spacing=0.004, rng=None):
    """Points on a top at `spacing` (x, y) with z = z_of(x, y)."""
    xs, ys = np.meshgrid(
        np.arange(x0 + spacing / 2, x1, spacing), np.arange(y0 + spacing / 2, y1, spacing)
    )
    x, y = xs.ravel(), ys.ravel()
    z = z_of(x, y)
    if rng is not None:
        z = z + rng.normal(0, 0.001, z.size)
    return x, y, z


def grid_of(*parts, nx=100, ny=60, x0=0.0, y0=-0.3):
    x = np.concatenate([p[0] for p in parts]).astype(np.float32)
    y = np.concatenate([p[1] for p in parts]).astype(np.float32)
    z = np.concatenate([p[2] for p in parts]).astype(np.float32)
    return height_grid(x, y, z, x0, y0, nx, ny, RES, CFG.top_band_m, CFG.overhang_gap_m)


def test_height_grid_statistics_and_top_cluster():
    x = np.array([0.005, 0.006, 0.015, 0.015, 0.015], np.float32)
    y = np.array([0.005, 0.005, 0.005, 0.005, 0.005], np.float32)
    z = np.array([0.10, 0.105, 0.20, 0.19, 0.05], np.float32)  # cell 1 holds a top and a face point
    g = height_grid(x, y, z, 0.0, 0.0, 3, 1, RES, top_band_m=0.012)
    assert list(g.count[0]) == [2, 2, 0]
    assert g.z[0, 0] == pytest.approx(0.1025) and g.z[0, 1] == pytest.approx(
        0.195
    )  # face point dropped
    assert g.z_range[0, 1] == pytest.approx(0.15) and g.z_range[0, 0] == pytest.approx(0.005)
    assert math.isnan(g.z[0, 2]) and list(g.cell_of_point) == [0, 0, 1, 1, 1]
    g = height_grid(
        np.array([-0.1], np.float32),
        np.array([0.0], np.float32),
        np.array([0.0], np.float32),
        0.0,
        0.0,
        3,
        1,
        RES,
    )
    assert g.cell_of_point[0] == -1 and g.count.sum() == 0


def test_floor_seen_under_an_overhang_does_not_make_a_two_surface_cell():
    """The pit floor seen under a floating slab lands in the slab's cells 0.6 m below its top: the
    cell stays one surface (its range is that of its top); a side-face point 10 cm down does not."""
    x = np.array([0.005, 0.006, 0.004, 0.015, 0.016, 0.014], np.float32)
    y = np.full(6, 0.005, np.float32)
    z = np.array([0.10, 0.102, -0.50, 0.10, 0.101, 0.0], np.float32)  # floor / face point
    g = height_grid(x, y, z, 0.0, 0.0, 2, 1, RES, CFG.top_band_m, CFG.overhang_gap_m)
    assert g.z_range[0, 0] == pytest.approx(0.002, abs=1e-6)
    assert g.z_range[0, 1] == pytest.approx(0.101, abs=1e-6)
    assert g.z[0, 0] == pytest.approx(0.101, abs=1e-6) and list(g.count[0]) == [2, 2]
    # a slab whose cells in a band hold floor points keeps that band: one plane, no hole
    top = sample_top(0.10, 0.40, -0.10, 0.10, lambda x, y: np.full(x.shape, 0.01))
    fx, fy = np.meshgrid(np.arange(0.1812, 0.32, 0.004), np.arange(-0.0988, 0.1, 0.004))
    floor = (fx.ravel(), fy.ravel(), np.full(fx.size, -0.59))
    planes, lab = segment_planes(grid_of(top, floor), CFG, (-0.5, 0.5))
    assert len(planes) == 1 and (lab[21:39, 11:39] == 0).all()


def test_fill_gaps_bridges_short_runs_only():
    z = np.zeros((1, 10))
    ok = np.ones((1, 10), bool)
    ok[0, 3] = False  # one empty cell: bridged
    ok[0, 6:8] = False  # two: not with max_run 1
    z2, ok2 = fill_gaps(np.where(ok, z, np.nan), ok, 1, 0.01)
    assert ok2[0, 3] and not ok2[0, 6] and not ok2[0, 7]
    # a cell with points that is not ok (side faces in a gap) blocks the run
    has = ok.copy()
    has[0, 3] = True
    _, ok3 = fill_gaps(np.where(ok, z, np.nan), ok, 1, 0.01, has)
    assert not ok3[0, 3]
    # ends at different heights are not bridged
    z[0, 4:] = 0.05
    _, ok4 = fill_gaps(np.where(ok, z, np.nan), ok, 1, 0.01)
    assert not ok4[0, 3]


def test_components_split_at_height_steps_and_gaps():
    z = np.zeros((4, 12))
    z[:, 6:] = 0.02  # a 2 cm step between columns 5 and 6
    ok = np.ones(z.shape, bool)
    ok[:, 3] = False  # an empty column
    lab, n = label_components(z, ok, 0.012)
    assert n == 3
    assert len({lab[0, 0], lab[0, 4], lab[0, 7]}) == 3 and lab[0, 3] == 0
    assert (lab[:, :3] == lab[0, 0]).all() and (lab[:, 6:] == lab[0, 7]).all()


def test_ransac_plane_ignores_outliers():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 0.3, 400), rng.uniform(0, 0.2, 400)
    z = 0.1 * x - 0.05 * y + 0.02
    z[:60] += rng.uniform(0.02, 0.1, 60)  # a side face's points
    coef, inl = fit_plane(x, y, z, np.ones(400), CFG, np.random.default_rng(1))
    assert coef == pytest.approx([0.1, -0.05, 0.02], abs=1e-6)
    assert not inl[:60].any() and inl[60:].all()


def test_coplanar_stones_apart_are_two_planes_and_steps_are_separated():
    flat = lambda x, y: np.full(x.shape, 0.0)  # noqa: E731
    a = sample_top(0.10, 0.40, -0.25, -0.02, flat)
    b = sample_top(0.10, 0.40, 0.01, 0.25, flat)  # 3 cm gap, same height
    c = sample_top(0.55, 0.80, -0.20, 0.20, lambda x, y: np.full(x.shape, 0.025))  # 2.5 cm higher
    d = sample_top(
        0.80, 0.95, -0.20, 0.20, lambda x, y: np.full(x.shape, 0.0)
    )  # touching c, 2.5 cm lower
    planes, lab = segment_planes(grid_of(a, b, c, d), CFG, (-1.0, 1.0))
    assert len(planes) == 4
    cs = sorted(round(p.c, 4) for p in planes)
    assert cs == pytest.approx([0.0, 0.0, 0.0, 0.025], abs=1e-4)
    ids = {int(lab[10, 25]), int(lab[50, 25]), int(lab[30, 65]), int(lab[30, 88])}
    assert len(ids) == 4 and -1 not in ids


def test_tilted_and_steep_planes():
    rng = np.random.default_rng(3)
    t15 = math.tan(math.radians(15))
    t30 = math.tan(math.radians(30))
    a = sample_top(0.05, 0.35, -0.2, 0.2, lambda x, y: t15 * (x - 0.05), rng=rng)
    b = sample_top(
        0.50, 0.90, -0.2, 0.2, lambda x, y: t30 * (y + 0.2) + 0.3, spacing=0.003
    )  # a ramp
    planes, _ = segment_planes(grid_of(a, b), CFG, (-1.0, 1.0))
    assert len(planes) == 1  # 30 deg is beyond max_tilt_deg = 20
    assert math.degrees(planes[0].tilt_rad) == pytest.approx(15.0, abs=0.3)
    assert planes[0].normal[2] == pytest.approx(math.cos(math.radians(15)), abs=1e-3)


def test_two_planes_in_one_component_are_split():
    """A 12 deg top meeting a flat one along an edge without a height jump: one component, two planes."""
    t = math.tan(math.radians(12))
    a = sample_top(0.10, 0.50, -0.2, 0.2, lambda x, y: np.zeros(x.shape))
    b = sample_top(0.50, 0.90, -0.2, 0.2, lambda x, y: t * (x - 0.5))
    planes, lab = segment_planes(grid_of(a, b), CFG, (-1.0, 1.0))
    assert len(planes) == 2
    slopes = sorted(round(p.a, 3) for p in planes)
    assert slopes == pytest.approx([0.0, t], abs=0.01)
    assert lab[30, 20] != lab[30, 80] and lab[30, 20] >= 0 and lab[30, 80] >= 0


def test_window_area_and_degenerate_strips_rejected():
    top = sample_top(
        0.1, 0.4, -0.2, 0.2, lambda x, y: np.full(x.shape, -0.8)
    )  # the pit, below the window
    tiny = sample_top(0.6, 0.63, 0.0, 0.03, lambda x, y: np.zeros(x.shape))  # 9 cells < 20
    strip = sample_top(
        0.7005, 0.7095, -0.2, 0.2, lambda x, y: np.zeros(x.shape)
    )  # one column of cells
    planes, lab = segment_planes(grid_of(top, tiny, strip), CFG, (-0.5, 0.5))
    assert planes == [] and (lab < 0).all()
