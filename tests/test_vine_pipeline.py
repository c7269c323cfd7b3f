"""End-to-end tests of phenoskel.vine.pipeline on a tiny generated scan (Fig. 5.2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from _vine_scan import tiny_scan_folder
from phenoskel.outputs import write_manifest
from phenoskel.vine import pipeline
from phenoskel.vine.pipeline import VinePipelineConfig, load_scan, run_scan, slider_layout

GIVEN = VinePipelineConfig(labels="given")


@pytest.fixture
def scan_folder(tmp_path):
    return tiny_scan_folder(tmp_path)


def test_tiny_scan_end_to_end(scan_folder, tmp_path):
    out = tmp_path / "result"
    result = run_scan(scan_folder, out, GIVEN)
    names = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert {"config.json", "phenotypes.json", "timings.json", "registration.json",
            "clouds/cane.ply", "clouds/cordon.ply"} <= names
    frames = ("side_00", "side_01", "down_00", "down_01")
    assert {f"figures/overlay_{f}.png" for f in frames} | {f"masks/{f}.png" for f in frames} <= names
    phenotypes = json.loads((out / "phenotypes.json").read_text())
    for key in ("cane_voxels", "cordon_voxels", "pole_distance", "skeleton_length", "cane_pixels",
                "brightness", "skeleton_2d_pixels", "cane_area", "iou_mean", "clusters"):
        assert key in phenotypes
    assert phenotypes["cane_voxels"] > 0 and phenotypes["cane_pixels"] > 0
    assert set(phenotypes["iou_per_image"]) == {"side_00", "side_01", "down_00", "down_01"}
    truth = phenotypes["truth"]
    assert truth["pose_prior"]["translation_mm"] > 0
    assert np.isfinite(truth["pose_registered"]["translation_mm_aligned"])
    assert truth["pruning_weight_kg"] > 0 and "cane_cloud" in truth
    # The visibility ceiling and the share of the visible centreline kept after each stage.
    assert 0 < truth["cane_cloud"]["visible_centreline"] <= 1
    stages = truth["visible_stages"]
    assert list(stages) == ["labelled", "stereo", "registered", "dilation", "far_view", "cane_cloud", "skeleton"]
    assert all(0 <= v <= 1 for v in stages.values())
    assert stages["labelled"] > 0.9  # the scan's own labels: every visible sample is cane in some frame
    assert stages["dilation"] <= stages["registered"] and stages["cane_cloud"] <= stages["far_view"] <= stages["dilation"]
    assert truth["cane_cloud"]["visible_coverage"] == stages["cane_cloud"]
    assert {"f1@5mm_visible", "f1@1cm_visible", "f1@2cm_visible"} <= set(truth["skeleton"])
    timings = json.loads((out / "timings.json").read_text())
    assert {"load", "segmentation", "stereo", "registration", "fusion", "skeleton", "reprojection",
            "features", "total"} <= set(timings)
    assert json.loads((out / "config.json").read_text())["labels"] == "given"
    if result.skeleton.edges.size:
        assert {"skeleton/skeleton.ply", "skeleton/segments.csv", "skeleton/skeleton.swc"} <= names
    assert not list(tmp_path.glob(".*partial"))


def test_model_labels_run_with_a_checkpoint(scan_folder, tmp_path):
    from phenoskel.segmentation.models import build_model
    from phenoskel.segmentation.train import TrainConfig, save_checkpoint

    config = TrainConfig(width=4)
    checkpoint = save_checkpoint(build_model("unet", **config.model_kwargs()), tmp_path / "tiny.pt", config=config)
    out = tmp_path / "model_result"
    # an untrained network's labels are noise: short cane pieces must not end the run here
    from phenoskel.skeleton import SkeletonConfig

    config = VinePipelineConfig(labels="model", checkpoint=str(checkpoint), overlays=False,
                                skeleton=SkeletonConfig(min_cluster_length=0.0))
    result = run_scan(scan_folder, out, config)
    assert result.timings["segmentation"] > 0
    assert all(fd.class_map.shape == (170, 204) for fd in result.frames)
    assert (out / "phenotypes.json").is_file() and not list((out / "figures").iterdir())


def test_missing_image_fails_naming_the_file(scan_folder, tmp_path):
    (scan_folder / "frames" / "down_01" / "right.png").unlink()
    out = tmp_path / "result"
    with pytest.raises(FileNotFoundError, match=r"down_01/right\.png"):
        run_scan(scan_folder, out, GIVEN)
    assert not out.exists() and not list(tmp_path.glob(".*partial"))


def test_wrong_size_calibration_fails_naming_the_file(scan_folder, tmp_path):
    path = scan_folder / "frames" / "side_01" / "calibration.json"
    calibration = json.loads(path.read_text())
    calibration["image_width"] = 2 * calibration["image_width"]
    path.write_text(json.dumps(calibration))
    with pytest.raises(ValueError, match=r"side_01/calibration\.json"):
        load_scan(scan_folder)


def test_given_labels_require_class_maps(scan_folder):
    for frame in (scan_folder / "frames").iterdir():
        (frame / "class.png").unlink()
    with pytest.raises(ValueError, match="no class map"):
        pipeline.run_vine(load_scan(scan_folder), GIVEN)


def test_failed_run_leaves_no_result(scan_folder, tmp_path, monkeypatch):
    out = tmp_path / "result"
    out.mkdir()
    write_manifest(out, "vine run")  # an earlier result of the same command: replaceable
    (out / "old.txt").write_text("previous result")

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pipeline, "_write_json", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        run_scan(scan_folder, out, GIVEN)
    assert (out / "old.txt").is_file() and not (out / "phenotypes.json").exists()
    assert not list(tmp_path.glob(".*partial"))


def test_slider_layout_from_frame_names():
    assert slider_layout(["side_00", "side_01", "down_00"]) == (["side", "side", "down"], [0.0, 1.0, 0.0])
    assert slider_layout(["cams01_3", "cams23_3"]) == (["cams01", "cams23"], [3.0, 3.0])
    assert slider_layout(["a", "b"]) == (["all", "all"], [0.0, 1.0])
    assert slider_layout(["0007", "0003"]) == (["all", "all"], [7.0, 3.0])
    assert slider_layout(["left_a", "x_1"]) == (["all", "all"], [0.0, 1.0])


def test_config_validates():
    with pytest.raises(ValueError, match="labels"):
        VinePipelineConfig(labels="truth")
    with pytest.raises(ValueError, match="min_depth"):
        VinePipelineConfig(min_depth=3.0, max_depth=2.0)
    with pytest.raises(ValueError, match="confirm_points"):
        VinePipelineConfig(confirm_points="some")
    with pytest.raises(ValueError, match="confirm_min_views"):
        VinePipelineConfig(confirm_min_views=0)


def test_cli_run_prints_where_results_are(scan_folder, tmp_path):
    from typer.testing import CliRunner

    from phenoskel.cli import app

    out = tmp_path / "cli_result"
    result = CliRunner().invoke(app, ["vine", "run", str(scan_folder), "--out", str(out), "--labels", "given"])
    assert result.exit_code == 0, result.output
    assert str(out / "phenotypes.json") in result.output and "overlay" in result.output
    bad = CliRunner().invoke(app, ["vine", "run", str(tmp_path / "nope"), "--out", str(out), "--labels", "given"])
    assert bad.exit_code == 2 and "nope" in bad.output


def test_two_runs_give_the_same_bytes(tmp_path):
    # Large enough that each ICP sums a few thousand correspondences in parallel.
    scan_folder = tiny_scan_folder(tmp_path, width=408, height=340)
    config = VinePipelineConfig(labels="given", overlays=False)
    first, second = (run_scan(scan_folder, tmp_path / name, config) for name in ("first", "second"))
    assert np.array_equal(first.poses, second.poses)
    for file in ("phenotypes.json", "registration.json", "clouds/cane.ply", "skeleton/skeleton.ply", "skeleton/segments.csv"):
        assert (tmp_path / "first" / file).read_bytes() == (tmp_path / "second" / file).read_bytes(), file
    assert first.phenotypes["clusters"] == second.phenotypes["clusters"]


def test_confirmation_keeps_the_fused_canes_and_drops_points_off_their_depth(scan_folder):
    # The real views and registered poses of a scan: the fused cane points are confirmed by
    # other views far more often than the same points 20 cm nearer their own camera. (At the
    # tiny scan's 170 x 204 pixels stereo depth is coarse: about half the true points confirm.)
    config = VinePipelineConfig(labels="given", confirm_points="all")
    scan = load_scan(scan_folder)
    class_maps = pipeline.segment_frames(scan, config)
    frames = [pipeline.stereo_frame(f, labels, config) for f, labels in zip(scan.frames, class_maps)]
    _, registration = pipeline.register_frames(scan, frames, config)
    fused = pipeline.fuse_frames(frames, registration.poses, config)
    cane = fused.select(fused.attributes["class"] == pipeline.CANE)
    kept = pipeline._confirmed(cane, scan, frames, registration.poses, config).mean()
    moved = cane.select(np.arange(len(cane)))
    moved.points[:] = cane.points - 0.2 * registration.poses[cane.attributes["view"]][:, :3, 2]  # camera z: its view axis
    assert len(cane) > 100 and kept > 0.4
    assert pipeline._confirmed(moved, scan, frames, registration.poses, config).mean() < kept / 3
