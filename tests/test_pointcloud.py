import numpy as np
import pytest

from phenoskel.pointcloud import (
    PointCloud,
    concatenate,
    radius_outlier_mask,
    read_cloud,
    remove_statistical_outliers,
    statistical_outlier_mask,
    voxel_downsample,
    voxel_indices,
    write_cloud,
)


@pytest.fixture
def cloud():
    rng = np.random.default_rng(0)
    return PointCloud(
        rng.uniform(-1, 1, (50, 3)),
        rng.integers(0, 256, (50, 3)).astype(np.uint8),
        {"class": rng.integers(0, 6, 50).astype(np.uint8), "view": rng.integers(0, 14, 50)},
    )


@pytest.mark.parametrize("name", ["c.ply", "c.pcd", "c.npz"])
@pytest.mark.parametrize("ascii", [False, True])
def test_round_trip_keeps_colours_and_attributes(tmp_path, cloud, name, ascii):
    write_cloud(tmp_path / name, cloud, ascii=ascii)
    back = read_cloud(tmp_path / name)
    tol = 1e-6 if name.endswith(".pcd") else 0.0  # PCD stores float32
    assert np.abs(back.points - cloud.points).max() <= tol
    assert np.array_equal(back.colors, cloud.colors)
    assert set(back.attributes) == {"class", "view"}
    for k in back.attributes:
        assert np.array_equal(back.attributes[k], cloud.attributes[k])


def test_xyz_round_trip_with_and_without_colour(tmp_path, cloud):
    write_cloud(tmp_path / "a.xyz", cloud)
    back = read_cloud(tmp_path / "a.xyz")
    assert np.allclose(back.points, cloud.points, atol=1e-6)
    assert np.array_equal(back.colors, cloud.colors)
    write_cloud(tmp_path / "b.xyz", PointCloud(cloud.points))
    assert read_cloud(tmp_path / "b.xyz").colors is None


def test_ply_without_colour_reads_with_colors_none(tmp_path, cloud):
    write_cloud(tmp_path / "n.ply", PointCloud(cloud.points))
    back = read_cloud(tmp_path / "n.ply")
    assert back.colors is None and back.attributes == {} and len(back) == 50


def test_empty_cloud_round_trips(tmp_path):
    for name in ("e.ply", "e.npz", "e.xyz"):
        write_cloud(tmp_path / name, PointCloud(np.empty((0, 3))))
        assert len(read_cloud(tmp_path / name)) == 0


def test_nan_points_error_or_drop(tmp_path):
    pts = np.array([[0.0, 0, 0], [np.nan, 0, 0], [1.0, 1, 1]])
    with pytest.raises(ValueError, match="1 of 3 points are NaN"):
        PointCloud(pts)
    assert len(PointCloud.from_arrays(pts, drop_nonfinite=True)) == 2
    np.savetxt(tmp_path / "nan.xyz", pts)
    with pytest.raises(ValueError, match=r"nan\.xyz: 1 of 3 points are NaN"):
        read_cloud(tmp_path / "nan.xyz")
    assert len(read_cloud(tmp_path / "nan.xyz", nonfinite="drop")) == 2


def test_unreadable_and_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.ply"):
        read_cloud(tmp_path / "missing.ply")
    (tmp_path / "junk.ply").write_bytes(b"this is not a ply file")
    with pytest.raises(ValueError, match=r"junk\.ply: cannot read point cloud"):
        read_cloud(tmp_path / "junk.ply")
    (tmp_path / "c.obj").write_text("v 0 0 0")
    with pytest.raises(ValueError, match="unknown point-cloud format '.obj'"):
        read_cloud(tmp_path / "c.obj")
    (tmp_path / "bad.xyz").write_text("1 2\n3 4\n")
    with pytest.raises(ValueError, match="bad.xyz.*3 .* or 6"):
        read_cloud(tmp_path / "bad.xyz")


def test_truncated_binary_pcd(tmp_path, cloud):
    write_cloud(tmp_path / "t.pcd", cloud)
    data = (tmp_path / "t.pcd").read_bytes()
    (tmp_path / "t.pcd").write_bytes(data[:-10])
    with pytest.raises(ValueError, match="t.pcd.*truncated"):
        read_cloud(tmp_path / "t.pcd")


def test_cloud_validation():
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        PointCloud(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="colors must have shape"):
        PointCloud(np.zeros((4, 3)), colors=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="attribute 'class'"):
        PointCloud(np.zeros((4, 3)), attributes={"class": np.zeros(3)})
    assert PointCloud(np.zeros((2, 3)), colors=np.ones((2, 3))).colors.tolist() == [[255] * 3] * 2
    assert PointCloud([]).points.shape == (0, 3)


def test_concatenate_and_select(cloud):
    both = concatenate([cloud, PointCloud(cloud.points[:5])])
    assert len(both) == 55 and both.colors is None and both.attributes == {}
    assert len(concatenate([])) == 0
    sub = cloud.select(cloud.attributes["class"] == 1)
    assert np.all(sub.attributes["class"] == 1)
    moved = cloud.transformed(np.diag([1.0, 1, 1, 1]) + np.pad([[0, 0, 0, 2]], ((2, 1), (0, 0)))[:4])
    assert np.allclose(moved.points[:, 2], cloud.points[:, 2] + 2)


def test_voxel_downsample_counts_and_labels():
    pts = np.array([[0.001, 0.001, 0.001], [0.009, 0.009, 0.009], [0.0051, 0.005, 0.005], [0.5, 0, 0]])
    c = PointCloud(pts, attributes={"class": np.array([2, 3, 1, 4], dtype=np.uint8)})
    down = voxel_downsample(c, 0.01)
    assert len(down) == 2
    first = down.points[:, 0].argmin()
    assert np.allclose(down.points[first], pts[:3].mean(axis=0))
    assert down.attributes["class"][first] == 1  # the point closest to the centroid
    inverse, counts = voxel_indices(pts, 0.01)
    assert sorted(counts.tolist()) == [1, 3] and len(inverse) == 4
    assert len(voxel_downsample(PointCloud(np.empty((0, 3))), 0.01)) == 0
    with pytest.raises(ValueError, match="voxel_size"):
        voxel_indices(pts, 0.0)


def test_outlier_removal():
    rng = np.random.default_rng(3)
    dense = rng.normal(0, 0.01, (200, 3))
    pts = np.vstack([dense, [[1.0, 1.0, 1.0]]])
    mask = radius_outlier_mask(pts, radius=0.05, min_neighbors=3)
    assert not mask[-1] and mask[:-1].mean() > 0.95
    assert not statistical_outlier_mask(pts, neighbors=8, std_ratio=2.0)[-1]
    assert len(remove_statistical_outliers(PointCloud(pts[:3]), neighbors=8)) == 3  # too few to judge
    assert radius_outlier_mask(np.empty((0, 3)), radius=0.1, min_neighbors=1).shape == (0,)
    with pytest.raises(ValueError, match="radius"):
        radius_outlier_mask(pts, radius=-1, min_neighbors=1)


def test_written_files_have_ordinary_permissions(tmp_path, cloud):
    import os
    import stat

    write_cloud(tmp_path / "p.ply", cloud)
    mode = stat.S_IMODE(os.stat(tmp_path / "p.ply").st_mode)
    mask = os.umask(0)
    os.umask(mask)
    assert mode == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir()] == ["p.ply"]  # no temporary file left behind
