"""One-sided view offset of thin canes (ours, after radius estimation)."""

import numpy as np
import pytest

from phenoskel.synth.cane_sampling import sample_cane_surfaces
from phenoskel.skeleton import SkeletonConfig, skeletonize
from phenoskel.skeleton.lines import Lines
from phenoskel.skeleton.view import offset_one_sided_view


def _axis_offset(skeleton):
    # Mean signed y of the nodes away from the ends: the true axis is y = z = 0.
    inner = (skeleton.nodes[:, 0] > 0.05) & (skeleton.nodes[:, 0] < 0.45)
    return float(np.mean(skeleton.nodes[inner, 1]))


def test_thin_cane_seen_from_one_side_moves_onto_its_axis():
    line = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    points, _ = sample_cane_surfaces(
        [line], [np.full(2, 0.004)], n_points=4000, noise=0.0005, gap_fraction=0.0,
        view_direction=np.array([0.0, 1.0, 0.0]), rng=0,
    )
    plain = _axis_offset(skeletonize(points))
    corrected = _axis_offset(skeletonize(points, SkeletonConfig(view_direction=(0.0, 1.0, 0.0))))
    # The seen half-tube's centroid is 2r/pi = 2.5 mm toward the camera (-y).
    assert plain < -0.0015
    assert abs(corrected) < 0.6 * abs(plain)


def test_junction_with_a_cylinder_segment_stays():
    ends = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    lines = Lines(ends, np.array([[0, 1], [1, 2]]), np.array([0.002, 0.02]), np.array([0, 0]))
    out = offset_one_sided_view(lines, np.array([True, False]), view_direction=(0, 1, 0))
    np.testing.assert_allclose(out.endpoints[:, 1], [2 / np.pi * 0.002, 0.0, 0.0])
    np.testing.assert_array_equal(lines.endpoints, ends)  # input untouched


@pytest.mark.parametrize("bad", [(0, 0, 0), (1, 2), (np.nan, 0, 1)])
def test_config_rejects_bad_view_direction(bad):
    with pytest.raises(ValueError, match="view_direction"):
        SkeletonConfig(view_direction=bad)


def test_config_view_direction_from_a_list():
    config = SkeletonConfig.from_dict({"view_direction": [0, 1, 0]})
    assert config.view_direction == (0.0, 1.0, 0.0)
    assert SkeletonConfig().view_direction is None and SkeletonConfig.thesis().view_direction is None


def test_config_rejects_a_scalar_view_direction():
    with pytest.raises(ValueError, match="view_direction"):
        SkeletonConfig(view_direction=5)
