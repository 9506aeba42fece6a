"""Paper Fig. 6: a lateral push on the standing robot. With the vibration damping controller the
body settles; without it the compliant robot rings much longer. The force-control parts are off
in the comparison (as in Fig. 6, the damping controller alone against no control); with the full
stabiliser the robot rides the push out too."""

import dataclasses

import numpy as np
import pytest

from motion_pc.controller import ControllerConfig
from motion_pc.stabilizer import StabilizerConfig
from tests.motion_pc.walking import Walk

pytestmark = pytest.mark.slow

PUSH_N, PUSH_S = 80.0, 0.1  # 8 N s on a 28 kg robot: ~0.29 m/s lateral


def push_response(**stab) -> tuple[np.ndarray, bool]:
    cfg = ControllerConfig(stabilizer=dataclasses.replace(StabilizerConfig(), **stab))
    w = Walk.standing(cfg=cfg)
    for _ in range(250):
        w.loop.tick()
    w.world.push((0.0, PUSH_N, 0.0), PUSH_S)
    y = np.zeros(1250)
    for i in range(len(y)):
        w.loop.tick()
        y[i] = w.world.truth().com[1]
    return y - y[-100:].mean(), w.world.fallen


def ringing_mm(y: np.ndarray, t0: float, t1: float) -> float:
    """Peak |CoM y| deviation between t0 and t1 after the push start [mm]."""
    return 1000.0 * float(np.abs(y[int(t0 / 0.002) : int(t1 / 0.002)]).max())


def test_damping_control_raises_damping():
    fig6 = dict(ankle_enabled=False, force_enabled=False, cp_feedback_enabled=False)
    y_on, fell_on = push_response(damping_enabled=True, **fig6)
    y_off, fell_off = push_response(damping_enabled=False, **fig6)
    assert not fell_on
    # both are pushed about as far...
    assert ringing_mm(y_on, 0.0, 0.4) == pytest.approx(ringing_mm(y_off, 0.0, 0.4), rel=0.5)
    # ...but only the uncontrolled one is still swinging: 0.5-1.5 s after the push
    on, off = ringing_mm(y_on, 0.5, 1.5), ringing_mm(y_off, 0.5, 1.5)
    assert fell_off or off > 5.0 * on
    assert on < 2.0


def test_full_stabiliser_rides_out_the_push():
    y, fell = push_response()
    assert not fell
    assert ringing_mm(y, 1.5, 2.4) < 2.0
