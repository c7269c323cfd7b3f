"""Labelled-image folders, bad inputs, the split by vine, crops and augmentations."""

import cv2
import numpy as np
import pytest
from _seg_toy import toy_scene, write_toy_folder

from phenoskel.segmentation import IGNORE_INDEX
from phenoskel.segmentation.augment import AugmentConfig, augment_crop, photometric
from phenoskel.segmentation.data import (
    CropDataset,
    find_labelled_images,
    read_pair,
    split_by_vine,
)


def test_folder_layout_groups_by_name_prefix(tmp_path):
    root = write_toy_folder(tmp_path, vines=3, views=2)
    samples = find_labelled_images(root)
    assert [s.name for s in samples] == ["vine0_0", "vine0_1", "vine1_0", "vine1_1", "vine2_0", "vine2_1"]
    assert [s.group for s in samples] == ["vine0", "vine0", "vine1", "vine1", "vine2", "vine2"]
    image, label = read_pair(samples[0])
    assert image.shape == (64, 80, 3) and image.dtype == np.uint8 and label.shape == (64, 80)


def test_groups_csv_overrides_the_prefix(tmp_path):
    root = write_toy_folder(tmp_path, vines=2, views=1)
    (root / "groups.csv").write_text("# name,vine\nvine0_0,A\nvine1_0,A\n")
    assert {s.group for s in find_labelled_images(root)} == {"A"}
    (root / "groups.csv").write_text("vine0_0\n")
    with pytest.raises(ValueError, match="groups.csv"):
        find_labelled_images(root)


def test_missing_label_file_is_a_clear_error(tmp_path):
    root = write_toy_folder(tmp_path, vines=1, views=2)
    (root / "labels" / "vine0_1.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"vine0_1.png has no label file"):
        find_labelled_images(root)


def test_mismatched_image_and_label_size_is_a_clear_error(tmp_path):
    root = write_toy_folder(tmp_path, vines=1, views=1)
    cv2.imwrite(str(root / "labels" / "vine0_0.png"), np.zeros((10, 12), np.uint8))
    with pytest.raises(ValueError, match=r"is 80x64 but its label .* is 12x10"):
        read_pair(find_labelled_images(root)[0])


def test_label_values_that_are_not_classes_are_rejected(tmp_path):
    root = write_toy_folder(tmp_path, vines=1, views=1)
    cv2.imwrite(str(root / "labels" / "vine0_0.png"), np.full((64, 80), 9, np.uint8))
    with pytest.raises(ValueError, match=r"values \[9\]"):
        read_pair(find_labelled_images(root)[0])


def test_colour_label_png_is_rejected(tmp_path):
    root = write_toy_folder(tmp_path, vines=1, views=1)
    cv2.imwrite(str(root / "labels" / "vine0_0.png"), np.zeros((64, 80, 3), np.uint8))
    with pytest.raises(ValueError, match="single-channel"):
        read_pair(find_labelled_images(root)[0])


def test_missing_or_empty_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        find_labelled_images(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="no images/ folder.*no scans"):
        find_labelled_images(tmp_path)
    (tmp_path / "images").mkdir()
    with pytest.raises(ValueError, match="no labelled images"):
        find_labelled_images(tmp_path)


@pytest.mark.parametrize("seed", range(4))
def test_split_keeps_each_vine_in_one_split_and_is_70_20_10(tmp_path, seed):
    from pathlib import Path

    from phenoskel.segmentation.data import LabelledImage

    samples = [LabelledImage(f"{i}", Path(f"{i}.png"), Path(f"{i}.png"), f"vine{i // 3}") for i in range(60)]
    split = split_by_vine(samples, seed=seed)
    vines = [{s.group for s in part} for part in (split.train, split.val, split.test)]
    assert not (vines[0] & vines[1]) and not (vines[0] & vines[2]) and not (vines[1] & vines[2])
    assert (len(split.train), len(split.val), len(split.test)) == (42, 12, 6)
    assert split_by_vine(samples, seed=seed) == split


def test_split_of_three_vines_fills_every_split_and_checks_input():
    from pathlib import Path

    from phenoskel.segmentation.data import LabelledImage

    samples = [LabelledImage(f"{i}", Path(f"{i}.png"), Path(f"{i}.png"), f"v{i}") for i in range(3)]
    split = split_by_vine(samples)
    assert (len(split.train), len(split.val), len(split.test)) == (1, 1, 1)
    with pytest.raises(ValueError, match="empty"):
        split_by_vine([])
    with pytest.raises(ValueError, match="fractions"):
        split_by_vine(samples, fractions=(0.5, 0.5, 0.5))


def test_crops_are_reproducible_and_sized():
    image, label = toy_scene(0)
    ds = CropDataset([image], [label], crop_size=32, length=4, augment=AugmentConfig(photometric=True), seed=3)
    a, b = ds[2], ds[2]
    assert a[0].shape == (32, 32, 3) and a[1].shape == (32, 32)
    assert (a[0] == b[0]).all() and (a[1] == b[1]).all()
    ds.set_epoch(1)
    assert not (ds[2][0] == a[0]).all()


def test_centred_crop_contains_the_centre_pixel():
    image, label = toy_scene(1)
    rng = np.random.default_rng(0)
    label = np.zeros_like(label)
    label[5, 70] = 5
    for _ in range(20):
        _, crop = augment_crop(image, label, crop_size=16, center=(5, 70), config=AugmentConfig.none(), rng=rng)
        assert (crop == 5).sum() == 1


def test_class_centring_samples_a_class_seen_in_one_image_as_often_as_a_common_one():
    # 9 images show only cane (1); one shows a small sign (5) as well
    images = [np.zeros((64, 64, 3), np.uint8) for _ in range(10)]
    labels = [np.zeros((64, 64), np.uint8) for _ in range(10)]
    for label in labels:
        label[:, 30:32] = 1
    labels[0][2:6, 2:6] = 5
    counts = {}
    for centring in ("image", "class"):
        ds = CropDataset(images, labels, crop_size=8, length=400, augment=AugmentConfig.none(), rare_class_prob=1.0, centring=centring)
        counts[centring] = sum(int((ds[i][1] == 5).any()) for i in range(len(ds)))
    # "image": the sign image is drawn 1 time in 10 and its sign half of those times (~20 of 400)
    assert counts["image"] < 40
    # "class": sign and cane each drawn half the time (~200 of 400)
    assert 160 < counts["class"] < 240
    with pytest.raises(ValueError, match="centring"):
        CropDataset(images, labels, crop_size=8, length=4, augment=AugmentConfig.none(), centring="pixel")


def test_crop_larger_than_image_is_padded_with_ignore():
    image, label = np.full((10, 12, 3), 7, np.uint8), np.ones((10, 12), np.uint8)
    out, lab = augment_crop(image, label, crop_size=20, config=AugmentConfig.none(), rng=np.random.default_rng(0))
    assert (lab == 1).sum() == 120 and (lab == IGNORE_INDEX).sum() == 400 - 120
    assert (out[lab == 1] == 7).all() and (out[lab == IGNORE_INDEX] == 0).all()


def test_each_augmentation_switch_acts_alone():
    image, label = toy_scene(2)
    base = AugmentConfig.none()
    rng = lambda: np.random.default_rng(5)  # noqa: E731
    plain = augment_crop(image, label, crop_size=48, config=base, rng=rng())
    cut = augment_crop(image, label, crop_size=48, config=AugmentConfig(rotation=False, resize=False, photometric=False), rng=rng())
    assert (cut[1] == IGNORE_INDEX).any() and not (plain[1] == IGNORE_INDEX).any()
    photo = photometric(image, brightness=0.2, contrast=0.2, saturation=0.2, hue=0.05, rng=rng())
    assert photo.shape == image.shape and photo.dtype == np.uint8 and not (photo == image).all()
    still = photometric(image, brightness=0, contrast=0, saturation=0, hue=0, rng=rng())
    assert np.abs(still.astype(int) - image).max() <= 1


def test_augment_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="does not match"):
        augment_crop(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5), np.uint8), crop_size=4, config=AugmentConfig(), rng=np.random.default_rng())
    with pytest.raises(ValueError, match="uint8"):
        augment_crop(np.zeros((4, 4), np.uint8), np.zeros((4, 4), np.uint8), crop_size=4, config=AugmentConfig(), rng=np.random.default_rng())


def _write_toy_scan(folder, name, *, with_labels=True):
    from phenoskel.datasets.scan import Frame, Scan
    from phenoskel.datasets.synthetic import write_scan
    from phenoskel.geometry import PinholeCamera, StereoRig

    rig = StereoRig(PinholeCamera.from_fov(width=80, height=64, hfov_deg=60), baseline=0.1)
    frames = []
    for k in range(2):
        image, label = toy_scene(k)
        frames.append(Frame(f"side_{k:02d}", image, image, rig, np.eye(4), class_map=label if with_labels else None))
    return write_scan(Scan(name, frames), folder / name, contact_sheet=False)


def test_scan_format_dataset_is_read_frame_by_frame(tmp_path):
    _write_toy_scan(tmp_path, "vine_0000")
    _write_toy_scan(tmp_path, "vine_0001")
    samples = find_labelled_images(tmp_path)
    assert [s.name for s in samples] == ["vine_0000/side_00", "vine_0000/side_01", "vine_0001/side_00", "vine_0001/side_01"]
    assert [s.group for s in samples] == ["vine_0000", "vine_0000", "vine_0001", "vine_0001"]
    image, label = read_pair(samples[1])
    assert (label == toy_scene(1)[1]).all() and image.shape == (64, 80, 3)
    assert [s.name for s in find_labelled_images(tmp_path / "vine_0001")] == ["vine_0001/side_00", "vine_0001/side_01"]


def test_scan_without_class_maps_is_a_clear_error(tmp_path):
    _write_toy_scan(tmp_path, "vine_0000", with_labels=False)
    with pytest.raises(FileNotFoundError, match="has no class label map"):
        find_labelled_images(tmp_path)


def test_scan_folders_skip_a_scan_still_being_written(tmp_path):
    from phenoskel.segmentation.data import scan_folders

    for name in ("b", "a", ".c.partial"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "scan.json").write_text("{}")
    assert scan_folders(tmp_path) == [tmp_path / "a", tmp_path / "b"]
    assert scan_folders(tmp_path / "a") == [tmp_path / "a"]
