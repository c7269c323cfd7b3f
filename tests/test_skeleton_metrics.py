"""Ground-truth skeleton metrics on hand-computed cases."""

import numpy as np
import pytest

from phenoskel.skeleton import skeleton_from_segments
from phenoskel.skeleton.metrics import score_skeleton, true_junctions

TRUE = [np.array([[0.0, 0, 0], [1.0, 0, 0]])]
TRUE_R = [np.full(2, 0.005)]


def test_offset_skeleton_scores_by_tolerance():
    # 7 mm beside the truth: outside 5 mm, inside 1 cm.
    sk = skeleton_from_segments(np.array([[0, 0.007, 0], [1, 0.007, 0]]), [[0, 1]], [0.006])
    s = score_skeleton(sk, TRUE, TRUE_R)
    assert s.f1[0.005] == 0.0 and s.f1[0.01] == 1.0 and s.f1[0.02] == 1.0
    assert s.median_distance == pytest.approx(0.007)
    assert s.radius_error == pytest.approx(0.001)
    assert s.radius_relative_error == pytest.approx(0.2)
    assert s.components == 1 and s.length_ratio == pytest.approx(1.0)


def test_half_skeleton_precision_one_recall_half():
    sk = skeleton_from_segments(np.array([[0, 0, 0], [0.5, 0, 0]]), [[0, 1]], [0.005])
    s = score_skeleton(sk, TRUE, TRUE_R, spacing=0.001)
    assert s.precision[0.005] == 1.0
    assert s.recall[0.005] == pytest.approx(0.5, abs=0.01)
    assert s.f1[0.005] == pytest.approx(2 * 0.5 / 1.5, abs=0.01)
    assert s.length_ratio == pytest.approx(0.5)


def test_junctions_and_components():
    truth = [np.array([[0.0, 0, 0], [1, 0, 0]]), np.array([[0.5, 0, 0], [0.5, 0.5, 0]])]
    radii = [np.full(2, 0.005)] * 2
    assert true_junctions(truth).tolist() == [[0.5, 0.0, 0.0]]
    nodes = np.array([[0, 0, 0], [0.5, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0.5, 0.6, 0], [0.5, 0.7, 0]])
    sk = skeleton_from_segments(nodes, [[0, 1], [1, 2], [1, 3], [4, 5]], np.full(4, 0.005))
    s = score_skeleton(sk, truth, radii)
    assert s.junction_precision == 1.0 and s.junction_recall == 1.0
    assert s.components == 2
    assert s.precision[0.02] < 1.0  # the extra piece beyond the true branch


def test_empty_skeleton_and_bad_truth():
    empty = skeleton_from_segments(np.zeros((0, 3)), np.zeros((0, 2), int), [])
    s = score_skeleton(empty, TRUE, TRUE_R)
    assert s.f1[0.02] == 0.0 and s.components == 0
    with pytest.raises(ValueError, match="one radius array per centreline"):
        score_skeleton(empty, TRUE, [])
