"""Tracking gaps (NaN points) are completed before the trajectory goes to the learner."""
import numpy as np
import pytest

from bikvil_ingest.pipeline import fill_point_gaps


def test_interpolates_lost_points_and_centroid_for_never_seen():
    t = np.linspace(0, 1, 6)
    p = np.stack([np.stack([t, 2 * t, 0 * t], 1) + i for i in range(3)], 1).astype(np.float32)  # (6, 3, 3)
    truth = p.copy()
    p[2:4, 0] = np.nan                  # lost for two steps
    p[:, 2] = np.nan                    # never seen
    q = fill_point_gaps(t, p)
    assert np.isfinite(q).all()
    assert np.allclose(q[:, 0], truth[:, 0], atol=1e-6)          # linear motion is recovered exactly
    assert np.allclose(q[:, 2], q[:, :2].mean(axis=1))            # follows the centroid of the seen points
    assert np.array_equal(q[:, 1], truth[:, 1])                  # complete points are untouched


def test_object_never_tracked_is_an_error():
    with pytest.raises(ValueError, match="ever tracked"):
        fill_point_gaps(np.arange(3.0), np.full((3, 2, 3), np.nan))
