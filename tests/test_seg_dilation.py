"""Dilation for precision (Sec. 4.4)."""

import numpy as np
import pytest

from phenoskel.segmentation.dilation import dilate_for_precision, dilation_sweep


def _random_canes(seed, shape=(60, 80)):
    import cv2

    rng = np.random.default_rng(seed)
    mask = np.zeros(shape, np.uint8)
    for _ in range(6):
        p, q = rng.integers(0, shape[1], 2), rng.integers(0, shape[0], 2)
        cv2.line(mask, (int(p[0]), int(q[0])), (int(p[1]), int(q[1])), 1, int(rng.integers(1, 8)))
    return mask.astype(bool)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("k", [0, 1, 3, 6])
def test_never_adds_pixels_outside_the_mask(seed, k):
    mask = _random_canes(seed)
    kept = dilate_for_precision(mask, k=k)
    assert not (kept & ~mask).any()
    assert kept.any()


@pytest.mark.parametrize("k", [0, 1, 3])
def test_one_pixel_wide_cane_is_kept_whole(k):
    mask = np.zeros((20, 30), bool)
    mask[10, 2:28] = True  # horizontal
    mask[np.arange(0, 8), np.arange(0, 8) + 15] = True  # diagonal, apart from the other
    kept = dilate_for_precision(mask, k=k)
    assert (kept == mask).all()


def test_tiny_blob_with_empty_skeleton_is_not_deleted():
    mask = np.zeros((10, 10), bool)
    mask[4:6, 4:6] = True  # a 2x2 block; Zhang-Suen may thin it to nothing
    assert (dilate_for_precision(mask, k=1) == mask).all()


def test_larger_k_keeps_more_and_thick_edges_are_dropped():
    mask = np.zeros((21, 40), bool)
    mask[5:16, :] = True  # an 11-px-thick bar
    counts = [int(dilate_for_precision(mask, k=k).sum()) for k in range(1, 7)]
    assert counts == sorted(counts) and counts[0] < counts[-1] < mask.sum()


def test_empty_and_bad_inputs():
    assert not dilate_for_precision(np.zeros((5, 5), bool), k=2).any()
    with pytest.raises(ValueError, match="2-D"):
        dilate_for_precision(np.zeros((2, 2, 2), bool), k=1)
    with pytest.raises(ValueError, match="k must be >= 0"):
        dilate_for_precision(np.zeros((2, 2), bool), k=-1)


def test_sweep_raises_precision_when_errors_sit_on_cane_edges():
    truth = np.zeros((30, 60), np.uint8)
    truth[10:19, :] = 1  # a 9-px cane
    prediction = np.zeros_like(truth)
    prediction[8:21, :] = 1  # predicted 2 px too wide on each side
    rows = dilation_sweep([truth], [prediction], ks=(1, 3))
    assert [r.k for r in rows] == [1, 3, None]
    original = rows[-1]
    assert original.precision_mean == pytest.approx(9 / 13)
    assert original.kept_fraction == 1.0
    assert rows[0].precision_mean == pytest.approx(1.0)
    assert rows[0].kept_fraction < rows[1].kept_fraction < 1.0


def test_sweep_checks_inputs():
    with pytest.raises(ValueError, match="at least one"):
        dilation_sweep([], [])
    with pytest.raises(ValueError, match="does not match"):
        dilation_sweep([np.zeros((3, 3))], [np.zeros((3, 4))])
