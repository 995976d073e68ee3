"""A demonstration with a tracking gap (low-quality poses dropped) resampled without running back and forth."""

import numpy as np
from scipy.spatial.transform import Rotation

from executor.retarget import resample

RADIUS_M = 0.45
SPACING_M = 0.02
BACKWARD_TOL_RAD = np.radians(0.5)  # the resampled door angle may step back by this much at most
ARC_TOL_M = 0.02  # off the door's circle by at most this across the bridged gap (its chord's sagitta: 1.5 cm)


def door_demo(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Tip poses on a 0.45 m door opened 90 deg, turning with it, 3 mm noise; 25-50 deg lost (a dropout)."""
    t = np.linspace(0.0, np.pi / 2, 300)
    keep = (t < np.radians(25)) | (t > np.radians(50))
    t = t[keep]
    # a hand that sped up and slowed down on either side of the gap, as tracked
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(t, [0.0, 0.0, 1.0])).as_matrix()
    T[:, :3, 3] = np.stack([RADIUS_M * np.cos(t), RADIUS_M * np.sin(t), np.full(len(t), 0.8)], axis=1)
    T[:, :3, 3] += rng.normal(0.0, 0.003, (len(t), 3))
    return T, t


def test_a_tracking_gap_is_bridged_without_running_back_and_forth():
    T, _ = door_demo(np.random.default_rng(0))
    out = resample(T, spacing_m=SPACING_M)
    p = out[:, :3, 3]
    angle = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    assert np.diff(angle).min() > -BACKWARD_TOL_RAD
    assert np.abs(np.linalg.norm(p[:, :2], axis=1) - RADIUS_M).max() < ARC_TOL_M
    np.testing.assert_allclose(angle[[0, -1]], [0.0, np.pi / 2], atol=np.radians(1.0))
