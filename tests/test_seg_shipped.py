"""The cane UNet shipped with phenoskel, on generated vine views it never saw, against a score floor."""

import numpy as np
import pytest

from phenoskel.segmentation import CANE, DEFAULT_CHECKPOINT
from phenoskel.segmentation.infer import predict_image
from phenoskel.segmentation.metrics import segmentation_scores
from phenoskel.segmentation.train import load_checkpoint

# Measured on the four views below (vines 4242 and 4243, 612x512, not among the training vines
# 1000-1035): cane F1 0.762, macro-F1 over the classes present 0.789 (0.657 over all six: no
# view shows a sign, yet the model marks a few sign pixels); the floors leave room for
# other BLAS / CPU builds.
CANE_F1_FLOOR = 0.65
PRESENT_MACRO_FLOOR = 0.65
BACKGROUND_F1_FLOOR = 0.95


@pytest.fixture(scope="module")
def views():
    from phenoskel.synth.rig import SliderRigConfig, scan_vine
    from phenoskel.synth.vines import generate_vine

    frames = []
    for seed in (4242, 4243):
        frames += scan_vine(generate_vine(seed=seed), SliderRigConfig(positions=1), seed=seed, name=f"vine{seed}").frames
    return [(f.left, f.class_map) for f in frames]


def test_shipped_checkpoint_reaches_its_score_floor(views):
    model, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    truths = [label for _, label in views]
    predictions = [predict_image(model, image, tile=None).labels for image, _ in views]
    scores = segmentation_scores(truths, predictions)
    assert scores.images == len(views) == 4
    assert scores.f1[CANE] >= CANE_F1_FLOOR, scores.table()
    assert scores.macro_f1_present >= PRESENT_MACRO_FLOOR, scores.table()
    assert scores.f1[0] >= BACKGROUND_F1_FLOOR, scores.table()
    assert np.mean(predictions[0] == CANE) > 0  # the model marks canes, not only background
