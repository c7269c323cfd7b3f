"""The seed model shipped with phenoskel, on a small generated panicle view, against a score floor."""

import numpy as np
import pytest

from phenoskel.sorghum import seed_model
from phenoskel.sorghum.seed_eval import make_segmenter
from phenoskel.sorghum.seed_metrics import seed_scores

# Measured on the view below with the shipped checkpoint: network F1 0.945 (whole lit region;
# 0.951 in 120x90 tiles, 0.933 with two mirror images), baseline F1 0.498; the floors
# leave room for other BLAS / CPU builds.
NETWORK_F1_FLOOR = 0.85
MARGIN_OVER_BASELINE = 0.25


@pytest.fixture(scope="module")
def view():
    """The upper view of a small kafir head, 360x270 px at the 1440x1080 seed scale (a 4x longer
    focal length), so its seeds are the 10-25 px the model was trained on."""
    from phenoskel.synth.panicles import PanicleConfig, generate_panicle
    from phenoskel.synth.ring_rig import RingRigConfig, render_panicle_frames

    panicle = generate_panicle(PanicleConfig(species="kafir_compact", seed_count=800), seed=3)
    rig = RingRigConfig(width=360, height=270, focal_length_mm=18.0, views_per_ring=1)
    frame = [f for f in render_panicle_frames(panicle, rig, seed=3) if f.name.startswith("upper")][0]
    assert (frame.instance_map > 0).mean() > 0.05  # the view shows the head, not the stalk
    return frame.left, frame.instance_map.astype(np.int32)


def test_shipped_model_is_present_and_small():
    path = seed_model.resolve_checkpoint()
    assert path.stat().st_size < 10_000_000
    model, meta = seed_model.load_seed_checkpoint(path)
    assert meta["task"] == "sorghum_seeds" and len(meta["train_images"]) == 10
    assert meta["decode"]["calibration"] is not None
    assert seed_model.checkpoint_mirrors(meta) == 4  # its decoding was chosen on maps averaged over four mirror images


def test_shipped_model_finds_the_seeds_of_a_generated_view(view):
    image, truth = view
    found = make_segmenter()(image)  # the shipped model, whole lit region
    assert found.labels.shape == truth.shape and found.labels.dtype == np.int32
    assert np.all((found.confidence >= 0) & (found.confidence <= 1))
    network = seed_scores([truth], [found])
    baseline = seed_scores([truth], [make_segmenter("baseline")(image)])
    assert network.instance_f1 >= NETWORK_F1_FLOOR, network.summary()
    assert network.instance_f1 >= baseline.instance_f1 + MARGIN_OVER_BASELINE, (network.summary(), baseline.summary())


def test_tiles_and_whole_image_agree_on_the_shipped_model(view):
    image, truth = view
    whole = seed_scores([truth], [make_segmenter(mode="whole")(image)])
    tiles = seed_scores([truth], [make_segmenter(mode="tiles")(image)])
    assert abs(whole.instance_f1 - tiles.instance_f1) < 0.1


def test_missing_shipped_model_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(seed_model, "DEFAULT_CHECKPOINT", tmp_path / "seed_unet.pt")
    with pytest.raises(FileNotFoundError, match="seed model .* is missing"):
        make_segmenter("network")
    with pytest.raises(ValueError, match="either a model or a checkpoint"):
        make_segmenter("network", model=object(), checkpoint=tmp_path / "x.pt")
    assert make_segmenter("baseline")(np.zeros((40, 60, 3), np.uint8)).count == 0


def test_a_half_size_view_needs_the_scale_step(view):
    """The view at half size (seeds of 5-12 px, as at 720x540): enlarged 2x first, the shipped
    model scores F1 0.968 on it (recall 0.979), as it is 0.935 (recall 0.915; measured); the
    enlargement finds the small seeds. Floors leave room for other builds."""
    import cv2

    image, truth = view
    small = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA)
    small_truth = truth[1::2, 1::2]
    as_is = seed_scores([small_truth], [make_segmenter()(small)])
    found = make_segmenter(scale=2.0)(small)
    assert found.labels.shape == small_truth.shape
    enlarged = seed_scores([small_truth], [found])
    assert enlarged.instance_f1 >= NETWORK_F1_FLOOR, enlarged.summary()
    assert enlarged.instance_f1 > as_is.instance_f1, (enlarged.summary(), as_is.summary())
    assert enlarged.recall >= as_is.recall + 0.04, (enlarged.summary(), as_is.summary())
