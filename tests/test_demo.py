"""The demo writes its pictures and a labelled cloud."""

import numpy as np

from phenoskel.demo import run_demo
from phenoskel.pointcloud import read_cloud


def test_demo_writes_pictures_and_a_labelled_cloud(tmp_path, capsys):
    run_demo(tmp_path)
    for name in ("left.png", "right.png", "disparity.png", "labels.png", "cloud.ply"):
        assert (tmp_path / name).stat().st_size > 0, name
    cloud = read_cloud(tmp_path / "cloud.ply")
    assert len(cloud) > 1000 and cloud.colors is not None
    assert set(np.unique(cloud.attributes["class"])) <= {0, 1, 2, 3} and (cloud.attributes["class"] == 1).any()
    assert str(tmp_path.resolve()) in capsys.readouterr().out
