"""The shipped config file spells out the defaults; foothold/feeding helpers of `stepstone walk`."""

from pathlib import Path

import numpy as np
import pytest

import motion_pc
from motion_pc.controller import ControllerConfig, SwingConfig
from motion_pc.walk import FootstepFeed, WalkConfig, footstep_rows, start_poses, straight_footholds
from shared.config import ConfigError, load
from sim.courses import flat

DEFAULT = Path(motion_pc.__file__).parent / "config" / "default.toml"


def test_default_toml_is_the_defaults():
    assert load(WalkConfig, DEFAULT) == WalkConfig()
    with pytest.raises(ConfigError, match="controller.stabilizer.cp_gian"):
        load(WalkConfig, "[controller.stabilizer]\ncp_gian = 1.0\n")


def test_straight_footholds_alternate_and_close_the_feet():
    fh = straight_footholds(flat(), 5, 0.3)
    assert [f[0] for f in fh] == ["left", "right", "left", "right", "left"]
    assert [round(f[1], 9) for f in fh] == [0.3, 0.6, 0.9, 1.2, 1.2]
    assert all(abs(abs(f[2]) - 0.1) < 1e-12 for f in fh)
    rows = footstep_rows(fh, 0.5, 0.2)
    assert rows.shape == (5, 7) and np.allclose(rows[:, 5], 0.4) and np.allclose(rows[:, 6], 0.1)
    left, right = start_poses(flat())
    assert left == pytest.approx((0.0, 0.1, 0.0, 0.0)) and right == pytest.approx(
        (0.0, -0.1, 0.0, 0.0)
    )


def test_feed_tops_up_to_the_lookahead_and_reports_refusals():
    from motion_pc.controller import Controller

    c = Controller(ControllerConfig(swing=SwingConfig()), *start_poses(flat()))
    rows = footstep_rows(straight_footholds(flat(), 10, 0.3), 0.5, 0.2)
    feed = FootstepFeed(rows, 4)
    feed.top_up(c)
    assert c.sdb.n_steps == 4 and feed.next == 4 and not feed.exhausted
    feed.top_up(c)
    assert feed.next == 4  # full: nothing written
    bad = rows.copy()
    bad[0, 1] = 0.9  # 0.9 m from the stance foot
    f2 = FootstepFeed(bad, 4)
    c2 = Controller(ControllerConfig(), *start_poses(flat()))
    f2.top_up(c2)
    assert f2.exhausted and "0.5 m" in f2.refusal and c2.sdb.n_steps == 0
