"""ZMP tracking at 0.6 m/s (issue 2: RMS <= 2 cm, measured from the ankle F/T) and what each part
of it contributes: switching one off makes the tracking clearly worse. In torque mode the ankles
realise the stabiliser's desired ZMP better through the double supports."""

import dataclasses

import numpy as np
import pytest

from motion_pc.controller import ControllerConfig
from motion_pc.stabilizer import StabilizerConfig
from motion_pc.swing_zmp import SwingZmpConfig
from motion_pc.zmp_reference import DOUBLE
from tests.motion_pc.walking import Walk

pytestmark = pytest.mark.slow


def walk(cfg: ControllerConfig) -> tuple[float, float]:
    """(RMS ZMP error, RMS measured ZMP - desired ZMP in double support) of 8 steps at 0.6 m/s."""
    w = Walk.straight(8, 0.3, 0.5, cfg=cfg)
    err = []

    def post(lp) -> None:  # type: ignore[no-untyped-def]
        c = lp.controller
        if c.gait.phase == DOUBLE and lp.first_liftoff_s is not None and c.estimator.zmp_valid:
            err.append(c.estimator.zmp - c.stabilizer.czmp)

    w.loop.post_tick = post
    assert w.run() == "completed", w.world.fall_reason
    assert max(w.landing_errors_m) <= 0.02
    e = np.array(err)
    return w.loop.zmp_rms_m, float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def stab(**kw) -> StabilizerConfig:
    return dataclasses.replace(StabilizerConfig(), **kw)


@pytest.fixture(scope="module")
def full():
    return walk(ControllerConfig())


def test_full_stabiliser_tracks_within_2_cm(full):
    assert full[0] <= 0.02


@pytest.mark.parametrize(
    "cfg",
    [
        pytest.param(ControllerConfig(swing_zmp=SwingZmpConfig(enabled=False)), id="no-swing-zmp"),
        pytest.param(
            ControllerConfig(stabilizer=stab(leg_stiffness_n_per_m=0.0)), id="no-leg-compliance"
        ),
        pytest.param(ControllerConfig(stabilizer=stab(ankle_mode="admittance")), id="admittance"),
    ],
)
def test_each_part_matters(full, cfg):
    zmp, _ = walk(cfg)
    assert zmp > 1.15 * full[0]


def test_torque_mode_ankles_realise_the_desired_zmp_in_double_support(full):
    _, ds_admittance = walk(ControllerConfig(stabilizer=stab(ankle_mode="admittance")))
    assert full[1] < 0.8 * ds_admittance
