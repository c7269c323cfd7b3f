"""Skeleton exports: PLY (vertex + edge), segments CSV, SWC, PNG, and the CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from phenoskel.skeleton import read_ply, skeleton_from_segments, write_skeleton


def _square_with_tail():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1.0]]) * 0.1
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 4]])
    return skeleton_from_segments(nodes, edges, [0.004, 0.005, 0.006, 0.007, 0.008])


def test_skeleton_from_segments_counts():
    sk = _square_with_tail()
    assert sk.n_clusters == 1 and sk.n_junctions == 1
    assert np.isclose(sk.total_length, 0.5)
    assert np.isclose(sk.radius[4], 0.008)  # node radius = mean of its edges
    assert np.isclose(sk.radius[0], (0.004 + 0.007 + 0.008) / 3)


def test_exports_round_trip(tmp_path):
    sk = _square_with_tail()
    paths = write_skeleton(sk, tmp_path)
    assert sorted(p.name for p in paths.values()) == ["segments.csv", "skeleton.ply", "skeleton.png", "skeleton.swc"]
    back = read_ply(paths["ply"])
    np.testing.assert_allclose(back.nodes, sk.nodes)
    np.testing.assert_array_equal(back.edges, sk.edges)
    np.testing.assert_allclose(back.radius, sk.radius)

    table = np.loadtxt(paths["csv"], delimiter=",", skiprows=1)
    assert table.shape == (5, 9)
    np.testing.assert_allclose(table[:, 7], sk.edge_length, atol=1e-6)
    np.testing.assert_allclose(table[:, 6], sk.edge_radius, atol=1e-6)
    assert paths["csv"].read_text().splitlines()[0] == "start_x,start_y,start_z,end_x,end_y,end_z,radius,length,cluster"

    swc = paths["swc"].read_text().splitlines()
    samples = [line.split() for line in swc if not line.startswith("#")]
    assert len(samples) == 5 and sum(s[6] == "-1" for s in samples) == 1
    assert sum(line.startswith("# cycle_edge") for line in swc) == 1  # the square's 4th edge
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_read_ply_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.ply"):
        read_ply(tmp_path / "nope.ply")


def test_cli_skeletonize(tmp_path):
    from phenoskel.cli import app
    from phenoskel.pointcloud import PointCloud, write_cloud
    from phenoskel.synth.cane_sampling import sample_cane_surfaces

    points, _ = sample_cane_surfaces([np.array([[0, 0, 1.0], [0.4, 0, 1.0]])], [np.full(2, 0.005)], n_points=1500, rng=0)
    cloud = tmp_path / "cane.ply"
    write_cloud(cloud, PointCloud(points))
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"radius_prior": 0.004}))
    result = CliRunner().invoke(app, ["skeletonize", str(cloud), "--out", str(tmp_path / "out"), "--config", str(config), "--no-png"])
    assert result.exit_code == 0, result.output
    assert "clusters 1" in result.output and "get_lines_along_topology" in result.output
    assert (tmp_path / "out" / "skeleton.ply").is_file()
    assert json.loads((tmp_path / "out" / "skeleton_config.json").read_text())["radius_prior"] == 0.004

    config.write_text(json.dumps({"bogus": 1}))
    bad = CliRunner().invoke(app, ["skeletonize", str(cloud), "--out", str(tmp_path / "out"), "--config", str(config)])
    assert bad.exit_code == 2 and "unknown skeleton config keys: bogus" in bad.output
