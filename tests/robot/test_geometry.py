"""`robot.geometry`: the plain-float rotation -> quaternion agrees with the NumPy one on every branch."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from robot.geometry import matrix_to_quat, rows_to_quat


def test_rows_to_quat_is_matrix_to_quat_in_plain_floats():
    rots = Rotation.random(400, random_state=7).as_matrix()
    # the trace <= 0 branches (each axis the largest diagonal) and the identity
    extra = [np.diag(d) for d in ((1, -1, -1), (-1, 1, -1), (-1, -1, 1), (1, 1, 1))]
    for R in list(rots) + extra:
        q = rows_to_quat(R.tolist())
        assert isinstance(q[0], float) and q[0] >= 0.0
        assert np.allclose(q, matrix_to_quat(R), atol=1e-12)
        # and it is the rotation itself (scipy's quaternions are x, y, z, w)
        ref = Rotation.from_matrix(R).as_quat()
        ref = np.roll(ref, 1) * (1 if ref[3] >= 0 else -1)
        assert np.allclose(q, ref, atol=1e-9)
