"""Training: the loss falls, checkpoints round-trip, runs are reproducible and resumable."""

import json

import numpy as np
import pytest
import torch
from _seg_toy import write_toy_folder

from phenoskel.segmentation.augment import AugmentConfig
from phenoskel.segmentation.data import find_labelled_images
from phenoskel.segmentation.models import build_model
from phenoskel.segmentation.train import (
    TrainConfig,
    gpu_config,
    learning_rate,
    load_checkpoint,
    save_checkpoint,
    segmentation_loss,
    train,
)

TINY = TrainConfig(
    width=4, epochs=3, crops_per_epoch=16, batch_size=8, crop_size=40, learning_rate=1e-2,
    augment=AugmentConfig.none(), val_tile=64, val_overlap=16,
)


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    return find_labelled_images(write_toy_folder(tmp_path_factory.mktemp("toy"), vines=4, views=2))


def test_tiny_training_run_lowers_the_loss(samples, tmp_path):
    config = TrainConfig(**{**TINY.__dict__, "epochs": 6, "crops_per_epoch": 24})
    result = train(samples, tmp_path, config=config, progress=False)
    losses = [h["loss"] for h in result.history]
    assert losses[-1] < 0.8 * losses[0]
    assert all(h["seconds"] > 0 for h in result.history)  # each epoch's wall time, kept across resumes
    assert 0 <= result.best_val_macro_f1 <= 1 and 1 <= result.best_epoch <= 6
    meta = json.loads((tmp_path / "model.json").read_text())
    assert meta["model"] == "unet" and meta["metrics"]["epoch"] == result.best_epoch


def test_checkpoint_save_load_gives_identical_outputs(tmp_path):
    torch.manual_seed(0)
    model = build_model("unet", width=4).eval()
    path = save_checkpoint(model, tmp_path / "m.pt", config=TrainConfig(width=4))
    loaded, meta = load_checkpoint(path)
    x = torch.randn(1, 3, 45, 61)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
    assert meta["class_names"][1] == "cane"
    assert isinstance(torch.load(path, weights_only=True), dict)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_checkpoint(tmp_path / "none.pt")
    path = save_checkpoint(build_model("unet", width=4), tmp_path / "m.pt", config=TrainConfig(width=4))
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["model_kwargs"]["width"] = 8
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="do not match"):
        load_checkpoint(path)


def test_runs_are_reproducible_and_resume_matches_uninterrupted(samples, tmp_path, monkeypatch):

    full = train(samples, tmp_path / "full", config=TINY, progress=False)
    again = train(samples, tmp_path / "again", config=TINY, progress=False)
    assert [h["loss"] for h in full.history] == [h["loss"] for h in again.history]

    # Interrupt the same run during its third epoch's validation, then resume it.
    _train_interrupted_at_validation(3, monkeypatch, samples, tmp_path / "resumed", TINY)
    assert torch.load(tmp_path / "resumed" / "resume.pt", weights_only=True)["epoch"] == 2
    resumed = train(samples, tmp_path / "resumed", config=TINY, progress=False)
    np.testing.assert_allclose([h["loss"] for h in resumed.history], [h["loss"] for h in full.history], rtol=1e-6)
    assert resumed.best_val_macro_f1 == pytest.approx(full.best_val_macro_f1)

    with pytest.raises(ValueError, match="different training config"):
        train(samples, tmp_path / "resumed", config=TrainConfig(**{**TINY.__dict__, "epochs": 4}), progress=False)


def test_loss_ignores_unlabelled_pixels_and_weights_classes():
    logits = torch.zeros(1, 3, 2, 2, requires_grad=True)
    labels = torch.tensor([[[0, 1], [255, 255]]])
    loss = segmentation_loss(logits, labels, dice_weight=0.0)
    assert loss.item() == pytest.approx(np.log(3))
    weighted = segmentation_loss(logits, labels, class_weights=torch.tensor([1.0, 3.0, 1.0]), dice_weight=1.0)
    assert torch.isfinite(weighted)
    all_ignored = segmentation_loss(logits, torch.full((1, 2, 2), 255), dice_weight=1.0)
    assert torch.isnan(all_ignored) or all_ignored.item() >= 0


def test_config_round_trips_through_json_and_rejects_unknown_keys():
    config = gpu_config()
    assert TrainConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    with pytest.raises(ValueError, match="unknown training options"):
        TrainConfig.from_dict({"epochz": 3})


def test_too_few_vines_is_a_clear_error(tmp_path):
    samples = find_labelled_images(write_toy_folder(tmp_path / "d", vines=1, views=2))
    with pytest.raises(ValueError, match="at least 2 vines"):
        train(samples, tmp_path / "out", config=TINY, progress=False)


def test_shipped_checkpoint_loads_and_segments_an_odd_sized_image():
    from phenoskel.segmentation import DEFAULT_CHECKPOINT
    from phenoskel.segmentation.infer import predict_image

    model, meta = load_checkpoint(DEFAULT_CHECKPOINT)
    assert DEFAULT_CHECKPOINT.stat().st_size < 10 * 2**20
    assert meta["model"] == "unet" and meta["class_names"] == ["background", "cane", "cordon", "post", "leaf", "sign"]
    labels = predict_image(model, np.zeros((45, 71, 3), np.uint8), tile=None).labels
    assert labels.shape == (45, 71) and labels.max() < 6


def test_unweighted_cross_entropy_and_ce_only_train(samples, tmp_path):
    config = TrainConfig(**{**TINY.__dict__, "epochs": 1, "class_weighting": "none", "dice_weight": 0.0})
    result = train(samples, tmp_path, config=config, progress=False)
    assert len(result.history) == 1 and np.isfinite(result.history[0]["loss"])
    with pytest.raises(ValueError, match="class_weighting"):
        train(samples, tmp_path / "bad", config=TrainConfig(**{**TINY.__dict__, "class_weighting": "median"}), progress=False)


def test_learning_rate_schedules():
    cosine = TrainConfig(learning_rate=1e-3, lr_schedule="cosine")
    assert learning_rate(cosine, 0.0) == pytest.approx(1e-3)
    assert learning_rate(cosine, 0.5) == pytest.approx(5e-4)
    assert learning_rate(cosine, 1.0) == pytest.approx(0.0, abs=1e-12)
    poly = TrainConfig(learning_rate=1e-3)
    assert learning_rate(poly, 0.5) == pytest.approx(1e-3 * 0.5**0.9)
    with pytest.raises(ValueError, match="lr_schedule"):
        learning_rate(TrainConfig(lr_schedule="step"), 0.5)


def test_fine_tune_starts_from_init_checkpoint_and_ema_run_resumes(samples, tmp_path, monkeypatch):

    first = train(samples, tmp_path / "first", config=TINY, progress=False)
    # lr 0: the fine-tuned weights stay exactly the initial ones (EMA of constant weights too)
    frozen = TrainConfig(**{**TINY.__dict__, "epochs": 1, "learning_rate": 0.0, "init_checkpoint": str(first.checkpoint), "ema_decay": 0.9})
    train(samples, tmp_path / "frozen", config=frozen, progress=False)
    start = torch.load(first.checkpoint, weights_only=True)
    after = torch.load(tmp_path / "frozen" / "model.pt", weights_only=True)
    for name, value in start.items():
        if value.is_floating_point() and "running" not in name:
            torch.testing.assert_close(after[name], value)

    tune = TrainConfig(**{**TINY.__dict__, "init_checkpoint": str(first.checkpoint), "ema_decay": 0.9, "lr_schedule": "cosine"})
    full = train(samples, tmp_path / "full", config=tune, progress=False)
    _train_interrupted_at_validation(2, monkeypatch, samples, tmp_path / "resumed", tune)
    resumed = train(samples, tmp_path / "resumed", config=tune, progress=False)
    assert [h["val_macro_f1"] for h in resumed.history] == pytest.approx([h["val_macro_f1"] for h in full.history])

    with pytest.raises(FileNotFoundError, match="init_checkpoint"):
        train(samples, tmp_path / "missing", config=TrainConfig(**{**TINY.__dict__, "init_checkpoint": str(tmp_path / "nope.pt")}), progress=False)
    with pytest.raises(ValueError, match="does not fit"):
        train(samples, tmp_path / "wide", config=TrainConfig(**{**TINY.__dict__, "width": 6, "init_checkpoint": str(first.checkpoint)}), progress=False)


def _train_interrupted_at_validation(n, monkeypatch, samples, out, config):
    """Run ``train`` and kill it (KeyboardInterrupt) at its ``n``-th validation."""
    from phenoskel.segmentation import train as train_module

    validate, calls = train_module._validate, []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == n:
            raise KeyboardInterrupt
        return validate(*args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(train_module, "_validate", interrupted)
        with pytest.raises(KeyboardInterrupt):
            train(samples, out, config=config, progress=False)


def test_validation_every_n_epochs_keeps_the_best_validated_one(samples, tmp_path):
    config = TrainConfig(**{**TINY.__dict__, "epochs": 5, "val_every": 2})
    result = train(samples, tmp_path, config=config, progress=False)
    validated = [h["epoch"] for h in result.history if h["val_macro_f1"] is not None]
    assert validated == [2, 4, 5]  # every second epoch and the last
    assert result.best_epoch in validated
    with pytest.raises(ValueError, match="val_every"):
        TrainConfig(val_every=0)


def test_deeper_unet_round_trips_through_its_checkpoint(tmp_path):
    config = TrainConfig(width=4, unet_depth=5)
    assert config.model_kwargs() == {"width": 4, "depth": 5}
    assert TrainConfig(width=4).model_kwargs() == {"width": 4}  # older checkpoints' kwargs unchanged
    torch.manual_seed(0)
    model = build_model("unet", **config.model_kwargs()).eval()
    loaded, meta = load_checkpoint(save_checkpoint(model, tmp_path / "m.pt", config=config))
    x = torch.randn(1, 3, 37, 70)
    with torch.no_grad():
        assert loaded(x).shape == (1, 6, 37, 70) and torch.equal(model(x), loaded(x))
    assert meta["train_config"]["unet_depth"] == 5


def test_patience_stops_a_settled_run_and_a_resumed_run_stays_stopped(samples, tmp_path):
    config = TrainConfig(**{**TINY.__dict__, "epochs": 10, "learning_rate": 0.0, "patience": 2})  # nothing improves
    result = train(samples, tmp_path, config=config, progress=False)
    assert [h["epoch"] for h in result.history] == [1, 2, 3] and result.best_epoch == 1
    record = json.loads((tmp_path / "history.json").read_text())
    assert record["settled"] is True and record["epochs_run"] == 3
    again = train(samples, tmp_path, config=config, progress=False)
    assert len(again.history) == 3
    unsettled = train(samples, tmp_path / "all", config=TrainConfig(**{**TINY.__dict__, "learning_rate": 0.0}), progress=False)
    assert len(unsettled.history) == TINY.epochs
    with pytest.raises(ValueError, match="patience"):
        TrainConfig(patience=0)


def test_settled_counts_validations_after_a_late_best_and_skips_unscored_epochs():
    from phenoskel.segmentation.train import _settled

    def history(scores):  # val every 2nd epoch: None between validations
        return [{"epoch": e, "val_macro_f1": scores.get(e)} for e in range(1, 11)]

    scores = {2: 0.5, 4: 0.7, 6: 0.6, 8: 0.65, 10: 0.69}
    best = {"macro_f1": 0.7, "epoch": 4}
    assert _settled(history(scores), best, 3) and not _settled(history(scores), best, 4)
    assert not _settled(history(scores)[:7], best, 3)  # epochs 6 and 7: one validation after the best
    assert not _settled(history(scores), best, None) and not _settled([], {"macro_f1": -1.0, "epoch": -1}, 1)


def test_train_images_takes_a_subset_spread_over_the_train_vines(samples, tmp_path):
    from phenoskel.segmentation.data import split_by_vine, spread_over_vines

    train_split = split_by_vine(samples, seed=TINY.split_seed).train
    chosen = spread_over_vines(train_split, 2, seed=0)
    assert len(chosen) == 2 and len({s.group for s in chosen}) == min(2, len({s.group for s in train_split}))
    assert spread_over_vines(train_split, 2, seed=0) == chosen  # seeded
    result = train(samples, tmp_path, config=TrainConfig(**{**TINY.__dict__, "epochs": 1, "train_images": 2}), progress=False)
    assert len(result.history) == 1
    with pytest.raises(ValueError, match="train split has only"):
        train(samples, tmp_path / "big", config=TrainConfig(**{**TINY.__dict__, "train_images": 999}), progress=False)
    with pytest.raises(ValueError, match="cannot take 0 images"):
        spread_over_vines(train_split, 0)
