"""Per-class precision / recall / F1, macro-F1 and the confusion matrix (Sec. 4.3.1)."""

import json
import math

import numpy as np
import pytest

from phenoskel.segmentation.metrics import (
    confusion_matrix,
    scores_from_confusion,
    segmentation_scores,
    write_scores,
)


def test_f1_matches_a_hand_computed_example():
    # 3 classes, 10 pixels. Class 0: TP 3, FP 1, FN 1 -> F1 = 3 / (3 + 1) = 0.75
    # class 1: TP 2, FP 1, FN 2 -> P 2/3, R 1/2, F1 = 2 / (2 + 1.5) = 4/7
    # class 2: TP 1, FP 2, FN 1 -> P 1/3, R 1/2, F1 = 1 / (1 + 1.5) = 0.4
    truth = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2, 2])
    pred = np.array([0, 0, 0, 2, 1, 1, 0, 2, 2, 1])
    scores = segmentation_scores([truth], [pred], class_names=("a", "b", "c"))
    assert scores.confusion == [[3, 0, 1], [1, 2, 1], [0, 1, 1]]
    assert scores.precision == pytest.approx([0.75, 2 / 3, 1 / 3])
    assert scores.recall == pytest.approx([0.75, 0.5, 0.5])
    assert scores.f1 == pytest.approx([0.75, 4 / 7, 0.4])
    assert scores.macro_f1 == pytest.approx((0.75 + 4 / 7 + 0.4) / 3)
    assert scores.support == [4, 4, 2]


def test_ignore_index_pixels_are_skipped():
    truth = np.array([[0, 255], [1, 255]])
    pred = np.array([[0, 1], [1, 0]])
    assert confusion_matrix(truth, pred, num_classes=2).tolist() == [[1, 0], [0, 1]]


def test_class_absent_from_truth_and_prediction_is_nan_and_left_out_of_macro():
    scores = scores_from_confusion(np.array([[5, 0, 0], [0, 5, 0], [0, 0, 0]]), class_names=("a", "b", "c"))
    assert scores.f1[:2] == [1.0, 1.0] and math.isnan(scores.f1[2])
    assert scores.macro_f1 == 1.0


def test_predicted_but_absent_class_scores_zero():
    scores = scores_from_confusion(np.array([[5, 1], [0, 0]]), class_names=("a", "b"))
    assert scores.f1[1] == 0.0 and scores.precision[1] == 0.0 and scores.recall[1] == 0.0


def test_pooling_over_images_sums_pixels():
    t1, p1 = np.array([1, 1]), np.array([1, 0])
    t2, p2 = np.array([0, 0]), np.array([0, 0])
    scores = segmentation_scores([t1, t2], [p1, p2], class_names=("a", "b"))
    assert scores.confusion == [[2, 0], [1, 1]]


def test_bad_inputs_are_clear_errors():
    with pytest.raises(ValueError, match="does not match"):
        confusion_matrix(np.zeros((2, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="class ids"):
        confusion_matrix(np.array([7]), np.array([0]), num_classes=6)
    with pytest.raises(ValueError, match="square"):
        scores_from_confusion(np.zeros((2, 3)), class_names=("a", "b"))
    with pytest.raises(ValueError, match="at least one"):
        segmentation_scores([], [])


def test_write_scores_gives_json_table_and_png(tmp_path):
    truth = np.array([0, 1, 2, 3, 4, 5, 1, 1])
    scores = segmentation_scores([truth], [truth])
    json_path, png_path = write_scores(scores, tmp_path, stem="test")
    data = json.loads(json_path.read_text())
    assert data["macro_f1"] == 1.0 and data["class_names"][1] == "cane"
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = scores.table().splitlines()
    assert table[0].split() == ["Class", "1", "Class", "2", "Class", "3", "Class", "4", "Class", "5", "Class", "6"]
    assert table[1].split() == ["background", "cane", "cordon", "post", "leaf", "sign"]
    assert table[2].split() == ["1.000"] * 6


def test_macro_over_present_classes_leaves_out_a_class_only_the_prediction_has():
    truth = np.array([[0, 0, 1, 1]])
    pred = np.array([[0, 2, 1, 1]])  # one pixel of a class the image does not show
    scores = segmentation_scores([truth], [pred], class_names=("a", "b", "c"))
    assert scores.f1[2] == 0.0 and scores.images == 1
    assert scores.macro_f1 == pytest.approx((2 / 3 + 1.0 + 0.0) / 3)
    assert scores.macro_f1_present == pytest.approx((2 / 3 + 1.0) / 2)
    assert "over the classes present 0.833 (1 images)" in scores.table()
    assert np.isnan(scores_from_confusion(np.zeros((2, 2), int), class_names=("a", "b")).macro_f1_present)
