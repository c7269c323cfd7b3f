"""The demo writes its stereo pictures and labelled cloud, and runs the vine pipeline."""

import json

import numpy as np

from phenoskel.demo import run_demo
from phenoskel.pointcloud import read_cloud
from phenoskel.synth.rig import SliderRigConfig


def test_demo_writes_stereo_results_and_runs_the_vine_pipeline(tmp_path, capsys):
    run_demo(tmp_path, vine_rig=SliderRigConfig(width=204, height=170, positions=2))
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
    printed = capsys.readouterr().out
    assert str(tmp_path.resolve()) in printed and str((result / "phenotypes.json").resolve()) in printed
