"""The demo writes its stereo pictures and labelled cloud, runs the vine pipeline, scores the
seeds of a generated panicle and reconstructs and counts it."""

import json
import logging

import numpy as np

from phenoskel.demo import run_demo
from phenoskel.pointcloud import read_cloud
from phenoskel.synth.rig import SliderRigConfig
from phenoskel.synth.ring_rig import RingRigConfig


def test_demo_writes_stereo_results_and_runs_the_vine_pipeline(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="phenoskel")
    final = run_demo(tmp_path, vine_rig=SliderRigConfig(width=204, height=170, positions=2),
                     panicle_rig=RingRigConfig.full_resolution(views_per_ring=3))  # seeds at the 1440x1080 scale, both cameras see the head
    stereo = tmp_path / "stereo"
    for name in ("left.png", "right.png", "disparity.png", "labels.png", "cloud.ply"):
        assert (stereo / name).stat().st_size > 0, name
    cloud = read_cloud(stereo / "cloud.ply")
    assert len(cloud) > 1000 and cloud.colors is not None
    assert set(np.unique(cloud.attributes["class"])) <= {0, 1, 2, 3} and (cloud.attributes["class"] == 1).any()

    result = tmp_path / "vine" / "result"
    phenotypes = json.loads((result / "phenotypes.json").read_text())
    assert phenotypes["cane_voxels"] > 0 and 0.0 <= phenotypes["iou_mean"] <= 1.0
    assert (result / "skeleton" / "skeleton.ply").is_file()
    assert len(list((result / "figures").glob("overlay_*.png"))) == 4
    printed = caplog.text  # what each part found is logged, not printed
    assert final == tmp_path.resolve() and str(tmp_path.resolve()) in printed and str((result / "phenotypes.json").resolve()) in printed

    sorghum = tmp_path / "sorghum"
    scores = json.loads((sorghum / "seeds" / "scores.json").read_text())
    assert scores["images"] == 6 and scores["tp"] + scores["fn"] > 300  # every view scored against its seeds
    assert 0.0 <= scores["instance_f1"] <= 1.0
    assert (sorghum / "scan" / "panicle_truth.npz").is_file() and (sorghum / "scan" / "contact_sheet.png").is_file()
    assert str((sorghum / "seeds").resolve()) in printed and "panicle truth:" in printed
    reconstruction = json.loads((sorghum / "reconstruction" / "result.json").read_text())
    assert reconstruction["seed_count"] > 0 and "pose_error_mm_median" in reconstruction["truth"]
    assert (sorghum / "reconstruction" / "seed_sites.ply").is_file()
    assert str((sorghum / "reconstruction").resolve()) in printed and "seed count" in printed
    seedling = tmp_path / "seedling"
    assert (seedling / "seedling.ply").is_file() and "comment units mm" in (seedling / "skeleton" / "skeleton.ply").read_bytes()[:400].decode("ascii", "replace")
    recall = float(printed.split("seedling skeleton against its true stem and leaf midribs: recall ")[1].split(",")[0])
    assert recall > 0.9 and str((seedling / "skeleton").resolve()) in printed
    for part in ("vine", "sorghum"):  # each crop's part ends with its HTML report
        report = tmp_path / part / "report.html"
        assert "<table" in report.read_text() and str(report.resolve()) in printed
