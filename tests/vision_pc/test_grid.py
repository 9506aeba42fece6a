"""Steppable map queries against hand-solved cases."""

import math

import numpy as np
import pytest

from sim.course import Block
from vision_pc.grid import SteppableMap, edge_distance_grid, ground_truth_map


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
