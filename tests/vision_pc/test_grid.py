"""Steppable map queries against hand-solved cases."""

import math

import numpy as np
import pytest

from sim.course import Block
from vision_pc.grid import SteppableMap, edge_distance_grid, ground_truth_map
from vision_pc.known_ground import grown_back


def test_ground_truth_raster_and_queries():
    blocks = [
        Block("a", (0.5, 0.0, -0.05), (0.4, 0.2, 0.1)),
        Block("b", (1.2, 0.1, 0.0), (0.3, 0.3, 0.1)),
    ]
    m = ground_truth_map(blocks, (0.0, 0.0, 0.0), (0.0, 2.0), (-0.5, 0.5), 0.01)
    rid, h, d = m.query(np.array([[0.5, 0.0], [1.2, 0.1], [0.9, 0.0], [5.0, 0.0]]))
    assert list(rid) == [0, 1, -1, -1]
    assert h[0] == pytest.approx(0.0) and h[1] == pytest.approx(0.05) and math.isnan(h[2])
    assert d[0] == pytest.approx(0.1, abs=0.011)  # 0.1 m to the nearer (y) edge
    assert (m.region >= 0).sum() == pytest.approx(40 * 20 + 30 * 30, abs=40)
    ok, ids = m.on_one_plane(np.array([[[0.4, 0.0], [0.6, 0.05]], [[0.6, 0.0], [1.15, 0.1]]]))
    assert list(ok) == [True, False] and list(ids) == [0, -1]


def test_rotated_map_frame_matches_world():
    blocks = [Block("a", (1.0, 1.0, -0.05), (0.3, 0.3, 0.1), yaw=0.3)]
    m = ground_truth_map(blocks, (0.5, 0.5, math.pi / 4), (0.0, 1.5), (-0.5, 0.5), 0.01)
    rid, _, _ = m.query(np.array([[1.0, 1.0], [1.0 + 0.2, 1.0 - 0.2]]))
    assert list(rid) == [0, -1]
    ii, jj = np.nonzero(m.region == 0)
    assert blocks[0].contains_xy(m.cells_to_world(ii, jj), margin=-0.01).all()


def test_edge_distance_grid_square():
    r = np.full((11, 11), -1, np.int16)
    r[1:10, 1:10] = 3
    d = edge_distance_grid(r, 0.01)
    assert d[5, 5] == pytest.approx(
        0.045, abs=1e-6
    )  # centre of a 9-cell square: 4.5 cells to the outline
    assert d[1, 5] == pytest.approx(0.005) and d[0, 0] == 0.0


def test_empty_map_queries():
    m = SteppableMap.empty("no points in ROI")
    assert m.is_empty and m.reason == "no points in ROI"
    rid, h, d = m.query(np.zeros((3, 2)))
    assert (rid == -1).all() and np.isnan(h).all()


def _described(m: SteppableMap) -> list[tuple]:
    return [
        (r.id, r.normal, r.offset, r.height_m, r.n_cells, r.outline_xy.tobytes()) for r in m.regions
    ]


def test_a_relabelled_map_describes_its_regions_as_a_fresh_one_would():
    """`relabelled` keeps the regions no cell changed and describes the others again: the result is
    the same, bit for bit, as describing every region of the new labels from scratch. Cases: cells
    added to one region (a sole joined to it), one region's heights changed without its labels,
    one region removed, nothing changed."""
    blocks = [
        Block("a", (0.4, 0.0, -0.05), (0.3, 0.3, 0.1), yaw=0.2),
        Block("b", (0.9, 0.1, -0.02), (0.3, 0.25, 0.1), yaw=-0.3),
        Block("c", (1.4, -0.1, 0.03), (0.35, 0.3, 0.1)),
    ]
    base = ground_truth_map(blocks, (0.0, 0.0, 0.1), (0.0, 2.0), (-0.5, 0.5))
    normals = {0: (0.0, 0.0, 1.0), 1: (0.0, 0.6, 0.8), 2: (0.0, 0.0, 1.0)}
    base = base.relabelled(base.region, base.height, normals)
    grown = base.region.copy()
    grown[40:60, 0:30] = 0  # region 0 grows toward the map's near edge
    lifted = base.height.copy()
    lifted[base.region == 1] += 0.01
    removed = np.where(base.region == 2, -1, base.region)
    cases = [(grown, base.height), (base.region, lifted), (removed, base.height)]
    cases.append((base.region, base.height))
    for region, height in cases:
        got = base.relabelled(region, height, normals)
        fresh = SteppableMap.from_labels(
            region, height, base.resolution_m, base.pose_world, base.x_min_m, base.y_min_m, normals
        )
        assert _described(got) == _described(fresh)
        assert np.array_equal(got.edge_distance, fresh.edge_distance)
    # and the kept ones are kept, not described again
    again = base.relabelled(grown, base.height, normals)
    assert again.regions[1] is base.regions[1] and again.regions[0] is not base.regions[0]


def test_a_map_grown_behind_its_near_edge_describes_every_region_again():
    """A map grown behind its near edge (known_ground.grown_back) carries regions described on the
    old extent; relabelling it describes them on its own (the cell centres round differently)."""
    blocks = [Block("a", (0.4, 0.0, -0.05), (0.3, 0.3, 0.1), yaw=0.2)]
    base = ground_truth_map(blocks, (0.0, 0.0, 0.1), (0.0, 2.0), (-0.5, 0.5))
    grown = grown_back(base, base.x_min_m - 0.13)
    got = grown.relabelled(grown.region, grown.height)
    fresh = SteppableMap.from_labels(
        grown.region, grown.height, grown.resolution_m, grown.pose_world, grown.x_min_m,
        grown.y_min_m,
    )  # fmt: skip
    assert _described(got) == _described(fresh)
    assert got.regions[0] is not base.regions[0]
