"""Overlapping-tile inference and folder prediction."""

import cv2
import numpy as np
import pytest
import torch
from _seg_toy import toy_scene

from phenoskel.segmentation.infer import find_images, predict_folder, predict_image
from phenoskel.segmentation.models import build_model


def _model():
    torch.manual_seed(0)
    model = build_model("unet", width=4, depth=2)  # stride 4, receptive field < 30 px
    # Non-trivial batch-norm statistics so the test is not about an all-zero network.
    model.train()
    with torch.no_grad():
        for _ in range(3):
            model(torch.randn(2, 3, 32, 32))
    return model.eval()


def test_tiled_equals_whole_image_away_from_seams():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (150, 200, 3), dtype=np.uint8)
    model = _model()
    whole = predict_image(model, image, tile=None).probabilities
    tiled = predict_image(model, image, tile=96, overlap=32, batch_size=3).probabilities
    # Tile origins every 64 px; [64k + 32, 64k + 64) is covered by one tile only, at least
    # 32 px from that tile's edges. Keep 32 px from the image border as well.
    single = np.zeros(150, bool), np.zeros(200, bool)
    for axis, n in enumerate((150, 200)):
        for start in range(32, n - 32, 64):
            single[axis][start : min(start + 32, n - 32)] = True
    region = np.ix_(single[0], single[1])
    assert single[0].sum() > 40 and single[1].sum() > 60
    np.testing.assert_allclose(tiled[:, region[0], region[1]], whole[:, region[0], region[1]], atol=1e-5)
    # Across seams the blend stays close to the whole-image answer too.
    assert np.abs(tiled - whole)[:, 32:-32, 32:-32].mean() < 1e-3


def test_probabilities_sum_to_one_and_labels_are_their_argmax():
    image, _ = toy_scene(0, 70, 90)
    p = predict_image(_model(), image, tile=48, overlap=16)
    assert p.probabilities.shape == (6, 70, 90) and p.probabilities.dtype == np.float32
    np.testing.assert_allclose(p.probabilities.sum(axis=0), 1.0, atol=1e-5)
    assert (p.labels == p.probabilities.argmax(axis=0)).all() and p.labels.dtype == np.uint8


def test_tile_larger_than_image_is_whole_image_inference():
    image, _ = toy_scene(1, 30, 40)
    model = _model()
    a = predict_image(model, image, tile=256).probabilities
    b = predict_image(model, image, tile=None).probabilities
    assert (a == b).all()


def test_bad_arguments_are_clear_errors():
    model = _model()
    with pytest.raises(ValueError, match="overlap"):
        predict_image(model, np.zeros((10, 10, 3), np.uint8), tile=16, overlap=16)
    with pytest.raises(ValueError, match="uint8 RGB"):
        predict_image(model, np.zeros((10, 10), np.uint8))


def test_predict_folder_writes_label_maps(tmp_path):
    (tmp_path / "scan").mkdir()
    for i in range(2):
        image, _ = toy_scene(i, 40, 50)
        cv2.imwrite(str(tmp_path / "scan" / f"frame{i}.png"), image)
    images = find_images(tmp_path / "scan")
    written = predict_folder(_model(), images, tmp_path / "out", tile=32, overlap=8, save_probabilities=True, progress=False)
    assert [p.name for p in written] == ["frame0.png", "frame1.png"]
    labels = cv2.imread(str(written[0]), cv2.IMREAD_UNCHANGED)
    assert labels.shape == (40, 50) and labels.dtype == np.uint8 and labels.max() < 6
    assert np.load(tmp_path / "out" / "frame1_prob.npy").shape == (6, 40, 50)
    assert (tmp_path / "out" / "frame0_color.png").is_file()


def test_find_images_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        find_images(tmp_path / "missing")
    with pytest.raises(ValueError, match="no images"):
        find_images(tmp_path)


def test_find_images_of_a_scan_dataset_names_frames(tmp_path):
    from test_seg_data import _write_toy_scan

    _write_toy_scan(tmp_path, "vine_0000")
    _write_toy_scan(tmp_path, "vine_0001")
    found = find_images(tmp_path)
    assert [n for n, _ in found][:2] == ["vine_0000/side_00", "vine_0000/side_01"]
    assert [n for n, _ in find_images(tmp_path / "vine_0001")] == ["side_00", "side_01"]
    written = predict_folder(_model(), found[:2], tmp_path / "out", tile=None, progress=False)
    assert written[0] == tmp_path / "out" / "vine_0000" / "side_00.png"
