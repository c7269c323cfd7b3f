"""Seed network training, checkpoints and the ``phenoskel sorghum seeds`` commands on tiny
drawn-ellipse images."""

import json

import numpy as np
import pytest
import torch
from skimage.draw import ellipse
from typer.testing import CliRunner

from phenoskel.cli import app
from phenoskel.sorghum.seed_data import find_seed_images, write_seed_folder
from phenoskel.sorghum.seed_train import SeedCrops, SeedTrainConfig, seed_loss, train_seeds

runner = CliRunner()
TINY = dict(width=4, depth=2, epochs=2, crops_per_epoch=8, batch_size=4, crop_size=32, images=3, val_images=1)
TINY_ARGS = ["--width", "4", "--depth", "2", "--epochs", "2", "--crops-per-epoch", "8", "--batch-size", "4", "--crop-size", "32", "--images", "3", "--val-images", "1", "--threads", "1"]


def drawn_seeds(seed, shape=(48, 64), n=6):
    """Touching ellipses in a row on black: (RGB image, uint16 instance map)."""
    rng = np.random.default_rng(seed)
    image = np.zeros(shape + (3,), np.uint8)
    inst = np.zeros(shape, np.uint16)
    r, c = shape[0] / 2, 8.0
    for i in range(1, n + 1):
        rr, cc = ellipse(r + rng.uniform(-6, 6), c, rng.uniform(4, 6), rng.uniform(3, 4.5), shape=shape, rotation=rng.uniform(0, 3))
        inst[rr, cc] = i
        image[rr, cc] = rng.integers(150, 230, size=3)
        c += rng.uniform(7, 9)
    noise = rng.integers(0, 10, size=image.shape).astype(np.uint8)
    return np.maximum(image, noise), inst


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: these tiny networks gain nothing from more, and on a shared machine
    several threads per process spin against each other."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    items = [(f"sp{k % 2}_p{k}_0", *drawn_seeds(k)) for k in range(5)]
    return write_seed_folder(tmp_path_factory.mktemp("seeds") / "data", items)


def test_crops_are_reproducible_and_targets_follow_the_augmented_instances(data):
    from phenoskel.sorghum.seed_data import read_seed_pair

    pairs = [read_seed_pair(s) for s in find_seed_images(data)]
    crops = SeedCrops(pairs, SeedTrainConfig(crop_size=32, rotation_max_deg=15))
    a, b = crops.item(3, 7), crops.item(3, 7)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    image, classes, distance = a
    assert image.shape == (32, 32, 3) and classes.shape == distance.shape == (32, 32)
    assert set(np.unique(classes)) <= {0, 1, 2} and distance.max() <= 1
    assert (image[classes == 0].mean() < image[classes > 0].mean()) if (classes > 0).any() else True
    images, classes, distance = crops.batch(0, range(4))
    assert images.shape == (4, 32, 32, 3) and classes.dtype == np.uint8 and distance.dtype == np.float32


def test_tiny_training_lowers_the_loss_and_round_trips_the_checkpoint(data, tmp_path):
    from phenoskel.sorghum.seed_model import load_seed_checkpoint, seed_maps

    cfg = SeedTrainConfig(**{**TINY, "epochs": 4, "crops_per_epoch": 16, "learning_rate": 5e-3}, device="cpu")
    result = train_seeds(find_seed_images(data), tmp_path / "run", config=cfg, progress=False)
    losses = [e["loss"] for e in result.history]
    assert losses[-1] < losses[0]
    assert len(result.train_images) == 3 and len(result.val_images) == 1
    assert not set(result.train_images) & set(result.val_images)
    meta = json.loads((tmp_path / "run" / "model.json").read_text())
    assert meta["task"] == "sorghum_seeds" and meta["model"] == "seed_unet" and meta["train_images"] == result.train_images
    assert "calibration" in meta["decode"] and meta["metrics"]["epoch"] == result.best_epoch
    model, meta2 = load_seed_checkpoint(result.checkpoint)
    state = torch.load(result.checkpoint, weights_only=True)
    fresh = {k: v for k, v in model.state_dict().items()}
    assert meta["weights_dtype"] == "float16" and all(v.dtype == torch.float16 for v in state.values() if v.is_floating_point())
    assert all(torch.equal(state[k].to(fresh[k].dtype), fresh[k]) for k in state)
    probabilities, distance = seed_maps(model, drawn_seeds(9)[0])
    assert probabilities.shape == (1, 3, 48, 64) and np.allclose(probabilities.sum(axis=1), 1, atol=1e-5)
    assert ((distance >= 0) & (distance <= 1)).all()


def test_mirrored_averaging_is_symmetric_and_recorded_by_training(data, tmp_path):
    from phenoskel.sorghum.seed_model import checkpoint_mirrors, load_seed_checkpoint, seed_maps

    samples = find_seed_images(data)
    result = train_seeds(samples, tmp_path / "run", config=SeedTrainConfig(**TINY, device="cpu"), progress=False)
    model, meta = load_seed_checkpoint(result.checkpoint)
    assert meta["inference"] == {"mirrors": 4} and checkpoint_mirrors(meta) == 4  # the default training tunes with four
    image = drawn_seeds(9)[0]
    plain_p, plain_d = seed_maps(model, image)
    mirrored_p, mirrored_d = seed_maps(model, image[:, ::-1])
    p, d = seed_maps(model, image, mirrors=2)
    assert np.allclose(p, (plain_p + mirrored_p[..., ::-1]) / 2, atol=1e-6) and np.allclose(d, (plain_d + mirrored_d[..., ::-1]) / 2, atol=1e-6)
    up_p, up_d = seed_maps(model, image[::-1])
    both_p, both_d = seed_maps(model, image[::-1, ::-1])
    p4, d4 = seed_maps(model, image, mirrors=4)
    assert np.allclose(p4, (2 * p + up_p[..., ::-1, :] + both_p[..., ::-1, ::-1]) / 4, atol=1e-6)
    assert np.allclose(d4, (2 * d + up_d[..., ::-1, :] + both_d[..., ::-1, ::-1]) / 4, atol=1e-6)
    for mirrors, flipped in ((2, image[:, ::-1]), (4, image[:, ::-1]), (4, image[::-1])):  # a mirrored image gives the mirrored maps
        averaged_p, _ = seed_maps(model, image, mirrors=mirrors)
        other_p, _ = seed_maps(model, np.ascontiguousarray(flipped), mirrors=mirrors)
        axis = -1 if flipped.strides[1] < 0 else -2
        assert np.allclose(np.flip(other_p, axis), averaged_p, atol=1e-5)
    for bad in (3, 0, True, 2.0):
        with pytest.raises(ValueError, match="mirrors must be one of"):
            seed_maps(model, image, mirrors=bad)
    assert checkpoint_mirrors({}) == 1
    assert checkpoint_mirrors({"inference": {"flip": True}}) == 2 and checkpoint_mirrors({"inference": {"flip": False}}) == 1  # the older form
    with pytest.raises(ValueError, match="'inference' must be an object"):
        checkpoint_mirrors({"inference": True})
    for bad in ({"flip": "yes"}, {"mirrors": 3}, {"mirrors": True}):
        with pytest.raises(ValueError, match="'inference.(flip|mirrors)' must be"):
            checkpoint_mirrors({"inference": bad})
    assert SeedTrainConfig.from_dict({"tune_flip": True}).tune_mirrors == 2  # a model.json's train_config of the older form
    assert SeedTrainConfig.from_dict({"tune_flip": True, "tune_mirrors": 4}).tune_mirrors == 4
    with pytest.raises(ValueError, match="tune_flip must be true or false"):
        SeedTrainConfig.from_dict({"tune_flip": "no"})
    with pytest.raises(ValueError, match="tune_mirrors must be 1, 2 or 4"):
        SeedTrainConfig(tune_mirrors=3)


def test_fused_network_gives_the_same_maps(data):
    from phenoskel.segmentation.infer import fuse_for_inference
    from phenoskel.segmentation.models import build_model
    from phenoskel.sorghum.seed_model import seed_maps

    torch.manual_seed(0)
    model = build_model("seed_unet", 4, width=4, depth=2)
    model.train()(torch.rand(2, 3, 32, 32))  # batch norm statistics that are not the identity
    model.eval()
    fused = fuse_for_inference(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # the model itself is left as it was
    image = drawn_seeds(9)[0]
    for a, b in zip(seed_maps(model, image, mirrors=2), seed_maps(fused, image, mirrors=2)):
        assert np.allclose(a, b, atol=1e-4)
    plain = torch.nn.Sequential(torch.nn.Conv2d(3, 2, 1))  # nothing to fuse: an eval copy
    assert isinstance(fuse_for_inference(plain)[0], torch.nn.Conv2d)


def test_cli_mirrors_follow_the_checkpoint_unless_told(data, tmp_path):
    run = tmp_path / "run"
    assert runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(run), *TINY_ARGS]).exit_code == 0
    ckpt = str(run / "model.pt")
    for extra, expected in (([], 4), (["--mirrors", "1"], 1)):
        out = tmp_path / f"ev{len(extra)}"
        result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--checkpoint", ckpt, "--no-baseline", *extra, "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert json.loads((out / "scores.json").read_text())["mirrors"] == expected
    result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--checkpoint", ckpt, "--mirrors", "3", "--out", str(tmp_path / "bad")])
    _one_line_error(result, "--mirrors must be one of 1, 2, 4")


def test_cli_tune_rechooses_the_decoding_and_keeps_the_weights(data, tmp_path):
    run = tmp_path / "run"
    assert runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(run), *TINY_ARGS, "--images", "2"]).exit_code == 0
    tuned = tmp_path / "tuned"
    result = runner.invoke(app, ["sorghum", "seeds", "tune", str(data), "--checkpoint", str(run / "model.pt"), "--mirrors", "1", "--images", "1", "--out", str(tuned)])
    assert result.exit_code == 0, result.output
    assert (tuned / "model.pt").read_bytes() == (run / "model.pt").read_bytes()
    meta = json.loads((tuned / "model.json").read_text())
    assert meta["inference"] == {"mirrors": 1} and len(meta["tuned_on"]) == 1 and meta["tuned_on"][0] not in meta["train_images"]
    assert set(meta["decode"]) >= {"marker_threshold", "min_area", "calibration"} and "tuned_f1" in meta["metrics"]
    result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--checkpoint", str(tuned / "model.pt"), "--no-baseline", "--out", str(tmp_path / "ev")])
    assert result.exit_code == 0, result.output
    scores = json.loads((tmp_path / "ev" / "scores.json").read_text())
    seen = set(meta["train_images"]) | set(meta["val_images"]) | set(meta["tuned_on"])
    assert scores["mirrors"] == 1 and len(scores["per_image"]) == len(find_seed_images(data)) - len(seen)  # tuned images are not scored
    result = runner.invoke(app, ["sorghum", "seeds", "tune", str(data), "--checkpoint", str(run / "model.pt"), "--images", "0", "--out", str(tmp_path / "bad")])
    _one_line_error(result, "--images must be between 1 and")
    assert not (tmp_path / "bad").exists()


def test_bad_inference_settings_in_a_checkpoint_are_one_line_naming_the_file(data, tmp_path):
    from phenoskel.sorghum.seed_eval import make_segmenter
    from phenoskel.sorghum.seed_model import load_seed_checkpoint
    from phenoskel.sorghum.seed_train import retune_checkpoint

    run = tmp_path / "run"
    assert runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(run), *TINY_ARGS]).exit_code == 0
    good = json.loads((run / "model.json").read_text())
    model, meta = load_seed_checkpoint(run / "model.pt")
    with pytest.raises(ValueError, match="meta describes a model"):
        make_segmenter("network", meta=meta)
    with pytest.raises(ValueError, match="would overwrite it"):
        retune_checkpoint(run / "model.pt", find_seed_images(data), run, progress=False)
    for key, value, message in (("inference", True, "'inference' must be an object"), ("decode", {"marker": 0.3}, "unknown 'decode' setting"),
                                ("decode", [0.3], "'decode' must be an object"), ("metrics", 3, "'metrics' must be a JSON object")):
        (run / "model.json").write_text(json.dumps({**good, key: value}))
        with pytest.raises(ValueError, match=message) as caught:
            load_seed_checkpoint(run / "model.pt")
        assert str(run / "model.json") in str(caught.value)
        result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--checkpoint", str(run / "model.pt"), "--no-baseline", "--out", str(tmp_path / "ev")])
        _one_line_error(result, message)


def test_fine_tuning_starts_from_the_init_checkpoint(data, tmp_path):
    from phenoskel.sorghum.seed_model import load_seed_checkpoint

    samples = find_seed_images(data)
    first = train_seeds(samples, tmp_path / "first", config=SeedTrainConfig(**TINY, device="cpu"), progress=False)
    # learning rate 0: the fine-tuned weights stay exactly the initial ones (the batch-norm
    # statistics move with the new crops, so only the parameters are compared)
    frozen = SeedTrainConfig(**{**TINY, "epochs": 1, "learning_rate": 0.0}, init_checkpoint=str(first.checkpoint), device="cpu")
    tuned = train_seeds(samples, tmp_path / "frozen", config=frozen, progress=False)
    a, b = (dict(load_seed_checkpoint(c)[0].named_parameters()) for c in (first.checkpoint, tuned.checkpoint))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((tmp_path / "frozen" / "model.json").read_text())["train_config"]["init_checkpoint"] == str(first.checkpoint)
    with pytest.raises(ValueError, match="init_checkpoint .* is a seed_unet"):
        train_seeds(samples, tmp_path / "wide", config=SeedTrainConfig(**{**TINY, "width": 6}, init_checkpoint=str(first.checkpoint)), progress=False)
    with pytest.raises(FileNotFoundError, match="init_checkpoint"):
        train_seeds(samples, tmp_path / "none", config=SeedTrainConfig(**TINY, init_checkpoint=str(tmp_path / "nope.pt")), progress=False)
    # the CLI option; a cane model is refused in one line
    result = runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(tmp_path / "cli"), *TINY_ARGS, "--init-checkpoint", str(first.checkpoint)])
    assert result.exit_code == 0, result.output
    from phenoskel.segmentation.models import build_model
    from phenoskel.segmentation.train import TrainConfig, save_checkpoint

    cane = save_checkpoint(build_model("unet", 6, width=2, depth=1), tmp_path / "cane.pt", config=TrainConfig(width=2, unet_depth=1))
    result = runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(tmp_path / "cli2"), *TINY_ARGS, "--init-checkpoint", str(cane)])
    _one_line_error(result, "cane.pt", "not a sorghum seed model")


def test_loss_is_finite_and_needs_every_head():
    logits = torch.zeros(2, 4, 16, 16, requires_grad=True)
    classes = torch.zeros(2, 16, 16, dtype=torch.long)
    classes[:, 4:8, 4:8] = 1
    distance = torch.zeros(2, 16, 16)
    distance[:, 5:7, 5:7] = 1
    loss = seed_loss(logits, classes, distance, config=SeedTrainConfig())
    loss.backward()
    assert torch.isfinite(loss) and (logits.grad[:, 3].abs().sum() > 0) and (logits.grad[:, :3].abs().sum() > 0)


def test_config_round_trips_and_rejects_unknown_keys():
    cfg = SeedTrainConfig(images=5, resize_range=(0.9, 1.1))
    assert SeedTrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="unknown seed training options"):
        SeedTrainConfig.from_dict({"imagez": 3})
    with pytest.raises(ValueError, match="resize_range"):
        SeedTrainConfig(resize_range=(2.0, 1.0))


def test_cli_train_eval_predict(data, tmp_path):
    run = tmp_path / "run"
    result = runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(run), *TINY_ARGS])
    assert result.exit_code == 0, result.output
    assert "best validation instance F1" in result.output and (run / "model.pt").is_file()
    ckpt = str(run / "model.pt")
    result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--checkpoint", ckpt, "--out", str(tmp_path / "ev")])
    assert result.exit_code == 0, result.output
    scores = json.loads((tmp_path / "ev" / "scores.json").read_text())
    assert {"instance_f1", "precision", "recall", "count_mae", "ece", "touching_f1", "baseline"} <= set(scores)
    assert len(scores["per_image"]) == 1  # the 4 images used in training are left out
    assert (tmp_path / "ev" / "reliability.png").is_file() and (tmp_path / "ev" / "counts.png").is_file()
    result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--method", "baseline", "--out", str(tmp_path / "evb")])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "evb" / "scores.json").read_text())["instance_f1"] > 0.5
    for mode in ("tiles", "whole"):
        out = tmp_path / f"pred_{mode}"
        result = runner.invoke(app, ["sorghum", "seeds", "predict", str(data), "--checkpoint", ckpt, "--mode", mode, "--out", str(out)])
        assert result.exit_code == 0, result.output
        import cv2

        labels = cv2.imread(str(out / "sp0_p0_0.png"), cv2.IMREAD_UNCHANGED)
        records = json.loads((out / "sp0_p0_0.json").read_text())
        assert labels.dtype == np.uint16 and labels.shape == (48, 64)
        assert records["count"] == len(records["seeds"]) == int(labels.max())
        assert all(0 <= s["confidence"] <= 1 for s in records["seeds"])
        assert json.loads((out / "seeds.json").read_text())["images"] == 5


def test_cli_reads_scans(tmp_path):
    from phenoskel.datasets import Frame, Scan, write_scan
    from phenoskel.geometry import PinholeCamera, StereoRig

    rig = StereoRig(PinholeCamera.from_fov(width=64, height=48, hfov_deg=60), baseline=0.1)
    for k in range(2):
        frames = []
        for v in range(2):
            image, inst = drawn_seeds(10 * k + v)
            frames.append(Frame(f"f{v}", image, image, rig, np.eye(4), instance_map=inst))
        write_scan(Scan(f"sp{k}_pan{k}", frames), tmp_path / "dataset" / f"sp{k}_pan{k}", contact_sheet=False)
    samples = find_seed_images(tmp_path / "dataset")
    assert [s.name for s in samples] == ["sp0_pan0/f0", "sp0_pan0/f1", "sp1_pan1/f0", "sp1_pan1/f1"]
    assert {s.species for s in samples} == {"sp0", "sp1"} and samples[0].panicle == "sp0_pan0"
    result = runner.invoke(app, ["sorghum", "seeds", "predict", str(tmp_path / "dataset"), "--method", "baseline", "--out", str(tmp_path / "pred")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "pred" / "sp1_pan1" / "f1.png").is_file()


def _one_line_error(result, *needles):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and result.output.count("phenoskel: error:") == 1
    for needle in needles:
        assert needle in result.output, result.output


def test_cli_bad_inputs_are_one_clear_line(data, tmp_path):
    import shutil

    import cv2

    from phenoskel.segmentation.models import build_model
    from phenoskel.segmentation.train import TrainConfig, save_checkpoint

    seeds = ["sorghum", "seeds"]
    _one_line_error(runner.invoke(app, [*seeds, "train", str(tmp_path / "missing")]), "does not exist")
    # a cane model given to the seed commands
    cane = save_checkpoint(build_model("unet", 6, width=2, depth=1), tmp_path / "cane.pt", config=TrainConfig(width=2, unet_depth=1))
    _one_line_error(runner.invoke(app, [*seeds, "eval", str(data), "--checkpoint", str(cane)]), "cane.pt", "cane segmentation model")
    # a corrupt checkpoint
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    shutil.copy(tmp_path / "cane.json", tmp_path / "bad.json")
    meta = json.loads((tmp_path / "bad.json").read_text())
    (tmp_path / "bad.json").write_text(json.dumps({**meta, "task": "sorghum_seeds", "model": "seed_unet", "num_classes": 4, "model_kwargs": {"width": 2, "depth": 1}}))
    _one_line_error(runner.invoke(app, [*seeds, "predict", str(data), "--checkpoint", str(bad), "--out", str(tmp_path / "p")]), "bad.pt", "damaged")
    (tmp_path / "bad.json").write_text("{ not json")
    _one_line_error(runner.invoke(app, [*seeds, "predict", str(data), "--checkpoint", str(bad), "--out", str(tmp_path / "p")]), "bad.json", "not valid JSON")
    _one_line_error(runner.invoke(app, [*seeds, "predict", str(data), "--checkpoint", str(tmp_path / "none.pt")]), "none.pt", "does not exist")

    def broken(name, image=None, instances=None):
        folder = tmp_path / name
        shutil.copytree(data, folder)
        if image is not None:
            cv2.imwrite(str(folder / "images" / "sp0_p0_0.png"), image)
        if instances is not None:
            cv2.imwrite(str(folder / "instances" / "sp0_p0_0.png"), instances)
        return str(folder)

    method = ["--method", "baseline"]
    grey = np.zeros((48, 64), np.uint8)
    _one_line_error(runner.invoke(app, [*seeds, "eval", broken("grey", image=grey), *method]), "sp0_p0_0.png", "channel")
    small = np.zeros((30, 40, 3), np.uint8)
    _one_line_error(runner.invoke(app, [*seeds, "eval", broken("size", image=small), *method]), "sp0_p0_0.png", "40x30")
    classmap = np.ones((48, 64), np.uint8)
    _one_line_error(runner.invoke(app, [*seeds, "eval", broken("classmap", instances=classmap), *method]), "instances/sp0_p0_0.png", "not seed instances")
    rgb_labels = np.zeros((48, 64, 3), np.uint8)
    _one_line_error(runner.invoke(app, [*seeds, "eval", broken("rgb", instances=rgb_labels), *method]), "instances/sp0_p0_0.png", "single-channel")
    folder = broken("unpaired")
    (tmp_path / "unpaired" / "instances" / "sp1_p1_0.png").unlink()
    _one_line_error(runner.invoke(app, [*seeds, "eval", folder, *method]), "has no instance file")
    _one_line_error(runner.invoke(app, [*seeds, "eval", str(data), "--method", "magic"]), "method")
    _one_line_error(runner.invoke(app, [*seeds, "eval", str(data), "--method", "baseline", "--out", str(data)]), "is the input")


def test_every_command_has_help():
    for command in ("train", "eval", "predict"):
        result = runner.invoke(app, ["sorghum", "seeds", command, "--help"])
        assert result.exit_code == 0 and "Usage" in result.output


def test_cane_loader_refuses_a_seed_checkpoint(tmp_path):
    from phenoskel.segmentation.models import build_model
    from phenoskel.segmentation.train import CANE_TASK, TrainConfig, load_checkpoint, save_checkpoint
    from phenoskel.sorghum.seed_model import save_seed_checkpoint

    kwargs = {"width": 2, "depth": 1}
    seed = save_seed_checkpoint(build_model("seed_unet", 4, **kwargs), tmp_path / "seeds.pt", model_name="seed_unet",
                                model_kwargs=kwargs, train_config={})
    with pytest.raises(ValueError, match="not a cane segmentation model") as info:
        load_checkpoint(seed)
    assert "seeds.pt" in str(info.value)
    cane = save_checkpoint(build_model("unet", 6, width=2, depth=1), tmp_path / "cane.pt", config=TrainConfig(width=2, unet_depth=1))
    assert json.loads(cane.with_suffix(".json").read_text())["task"] == CANE_TASK
    load_checkpoint(cane)  # its own task loads


def test_contact_pixels_are_the_line_where_two_seeds_meet():
    from phenoskel.sorghum.seed_decode import seed_targets
    from phenoskel.sorghum.seed_train import contact_pixels

    inst = np.zeros((7, 10), np.int32)
    inst[1:6, 1:5] = 1
    inst[1:6, 5:9] = 2
    contact = contact_pixels(torch.from_numpy(seed_targets(inst)[0]).long()[None])[0].numpy()
    assert contact[2:5, 4:6].all() and contact.sum() == 6  # rows 2-4 of columns 4-5; the rows by the rim see background
    lone = np.zeros((7, 10), np.int32)
    lone[1:6, 1:5] = 1
    assert not contact_pixels(torch.from_numpy(seed_targets(lone)[0]).long()[None]).any()
    assert not contact_pixels(torch.zeros(1, 4, 4, dtype=torch.long)).any()  # no seeds at all


def test_contact_weight_raises_the_loss_of_a_wrong_contact_line():
    from phenoskel.sorghum.seed_decode import seed_targets

    inst = np.zeros((16, 16), np.int32)
    inst[3:12, 2:8] = 1
    inst[3:12, 8:14] = 2
    classes_np, distance_np = seed_targets(inst)
    classes, distance = torch.from_numpy(classes_np).long()[None], torch.from_numpy(distance_np)[None]
    logits = torch.zeros(1, 4, 16, 16)
    logits[0, 1][classes[0] > 0] = 4.0  # every seed pixel called interior: the contact line is lost
    plain = seed_loss(logits, classes, distance, config=SeedTrainConfig())
    weighted = seed_loss(logits, classes, distance, config=SeedTrainConfig(contact_weight=4.0))
    assert torch.isfinite(weighted) and weighted > plain
    with pytest.raises(ValueError, match="contact_weight"):
        SeedTrainConfig(contact_weight=-1.0)


def test_pixel_weights_of_one_leave_the_segmentation_loss_unchanged():
    from phenoskel.segmentation.train import segmentation_loss

    torch.manual_seed(0)
    logits, labels = torch.randn(2, 3, 8, 8), torch.randint(0, 3, (2, 8, 8))
    labels[0, 0, 0] = 255  # ignored
    weights = torch.tensor([0.5, 1.0, 2.0])
    for cw in (None, weights):
        a = segmentation_loss(logits, labels, class_weights=cw)
        b = segmentation_loss(logits, labels, class_weights=cw, pixel_weights=torch.ones(2, 8, 8))
        assert torch.allclose(a, b, atol=1e-6)


def test_cli_scale_enlarges_before_the_network_and_a_bad_scale_is_one_line(data, tmp_path):
    import cv2

    run = tmp_path / "run"
    assert runner.invoke(app, ["sorghum", "seeds", "train", str(data), "--out", str(run), *TINY_ARGS]).exit_code == 0
    ckpt = str(run / "model.pt")
    out = tmp_path / "pred"
    result = runner.invoke(app, ["sorghum", "seeds", "predict", str(data), "--checkpoint", ckpt, "--scale", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    labels = cv2.imread(str(out / "sp0_p0_0.png"), cv2.IMREAD_UNCHANGED)
    assert labels.shape == (48, 64) and json.loads((out / "seeds.json").read_text())["images"] == 5
    result = runner.invoke(app, ["sorghum", "seeds", "eval", str(data), "--checkpoint", ckpt, "--scale", "2", "--no-baseline", "--out", str(tmp_path / "ev")])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "ev" / "scores.json").read_text())["scale"] == 2.0
    result = runner.invoke(app, ["sorghum", "seeds", "predict", str(data), "--checkpoint", ckpt, "--scale", "0", "--out", str(tmp_path / "bad")])
    _one_line_error(result, "scale must be a positive number")
    assert not (tmp_path / "bad").exists()
