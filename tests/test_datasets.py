"""Scan format and loaders: exact round trips, the real-scan folder layouts, clear errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from phenoskel.datasets import (
    Frame,
    Scan,
    read_dataset_table,
    read_folder,
    read_ground_truth,
    read_scan,
    write_dataset_table,
    write_scan,
)
from phenoskel.datasets.io import read_calibration, read_image
from phenoskel.datasets.synthetic import DATASET_COLUMNS, dataset_row, depth_from_mm, depth_to_mm
from phenoskel.geometry import PinholeCamera, StereoRig, look_at
from phenoskel.synth.vines import generate_vine

W, H = 40, 30
RIG = StereoRig(PinholeCamera.from_fov(width=W, height=H, hfov_deg=60), baseline=0.11)


def _frame(name: str, rng: np.random.Generator, *, labels: bool = True) -> Frame:
    image = lambda: rng.integers(0, 256, (H, W, 3), dtype=np.uint8)  # noqa: E731
    depth = rng.uniform(0.4, 3.0, (H, W)).astype(np.float32)
    depth[0, :5] = np.nan
    prior = look_at([0.1, -1.0, 1.5], [0.1, 0.0, 1.6])
    true = prior.copy()
    true[:3, 3] += 0.01
    return Frame(
        name=name,
        left=image(),
        right=image(),
        rig=RIG,
        T_world_left=prior,
        T_world_left_true=true,
        class_map=rng.integers(0, 6, (H, W), dtype=np.uint8) if labels else None,
        instance_map=rng.integers(0, 60000, (H, W), dtype=np.uint16) if labels else None,
        depth=depth if labels else None,
        disparity=rng.uniform(1, 50, (H, W)).astype(np.float32) if labels else None,
    )


@pytest.fixture(scope="module")
def scan():
    rng = np.random.default_rng(0)
    truth = generate_vine(seed=2).ground_truth
    return Scan("vine_x", [_frame("side_00", rng), _frame("down_00", rng, labels=False)], truth, {"lighting": "day"})


def test_scan_round_trip_is_exact(scan, tmp_path):
    folder = write_scan(scan, tmp_path / "vine_x")
    back = read_scan(folder)
    assert back.name == "vine_x" and back.metadata == {"lighting": "day"}
    assert [f.name for f in back.frames] == ["side_00", "down_00"]
    for a, b in zip(scan.frames, back.frames):
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
        assert np.allclose(a.rig.camera.K, b.rig.camera.K) and a.rig.baseline == b.rig.baseline
        assert np.allclose(a.T_world_left, b.T_world_left) and np.allclose(a.T_world_left_true, b.T_world_left_true)
    a, b = scan.frames[0], back.frames[0]
    assert np.array_equal(a.class_map, b.class_map) and np.array_equal(a.instance_map, b.instance_map)
    assert b.instance_map.dtype == np.uint16
    assert np.array_equal(np.isnan(a.depth), np.isnan(b.depth))
    assert np.nanmax(np.abs(a.depth - b.depth)) <= 0.0005  # millimetre PNG
    assert np.array_equal(a.disparity, b.disparity)
    assert back.frames[1].class_map is None and back.frames[1].depth is None
    assert (folder / "contact_sheet.png").is_file() and not (tmp_path / ".vine_x.partial").exists()
    assert read_scan(folder, labels=False).frames[0].class_map is None


def test_read_scan_reads_only_the_maps_asked_for(scan, tmp_path):
    folder = write_scan(scan, tmp_path / "vine_x")
    frame = read_scan(folder, maps=("instance_map",)).frames[0]
    assert np.array_equal(frame.instance_map, scan.frames[0].instance_map)
    assert frame.class_map is None and frame.depth is None and frame.disparity is None
    assert read_scan(folder, maps=()).frames[0].instance_map is None
    with pytest.raises(ValueError, match="maps must be among"):
        read_scan(folder, maps=("colour",))


def test_ground_truth_round_trip(scan, tmp_path):
    write_scan(scan, tmp_path / "v", contact_sheet=False)
    truth = read_ground_truth(tmp_path / "v" / "ground_truth.npz")
    original = scan.ground_truth
    assert len(truth.canes) == len(original.canes) and len(truth.cordon) == len(original.cordon)
    for a, b in zip(original.canes, truth.canes):
        assert np.array_equal(a.centreline, b.centreline) and np.array_equal(a.radii, b.radii)
        assert (a.parent, a.source_vine) == (b.parent, b.source_vine)
    assert truth.pruning_weight == original.pruning_weight
    assert truth.pruning_weight_true == original.pruning_weight_true
    assert truth.metadata["seed"] == 2


def test_dataset_table_round_trip(scan, tmp_path):
    row = dataset_row(scan)
    assert set(row) == set(DATASET_COLUMNS)
    write_dataset_table([row, row | {"scan": "vine_y"}], tmp_path / "dataset.csv")
    rows = read_dataset_table(tmp_path)
    assert [r["scan"] for r in rows] == ["vine_x", "vine_y"]
    assert float(rows[0]["pruning_weight_kg"]) == pytest.approx(scan.ground_truth.pruning_weight, abs=1e-4)
    with pytest.raises(FileNotFoundError, match="dataset.csv"):
        read_dataset_table(tmp_path / "nowhere")


def test_depth_mm_encoding_edges():
    depth = np.array([[np.nan, 0.0, -1.0, 0.0004, 1.2344, 70.0]])
    mm = depth_to_mm(depth)
    assert mm.dtype == np.uint16 and mm.tolist() == [[0, 0, 0, 0, 1234, 0]]
    back = depth_from_mm(mm)
    assert np.isnan(back[0, :4]).all() and np.isnan(back[0, 5]) and back[0, 4] == pytest.approx(1.234)


def test_truncated_png_names_the_file(scan, tmp_path):
    folder = write_scan(scan, tmp_path / "v", contact_sheet=False)
    png = folder / "frames" / "side_00" / "left.png"
    png.write_bytes(png.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"side_00/left\.png.*truncated"):
        read_scan(folder)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty.png"):
        read_image(empty)


def test_missing_calibration_names_the_file(scan, tmp_path):
    folder = write_scan(scan, tmp_path / "v", contact_sheet=False)
    calibration = folder / "frames" / "down_00" / "calibration.json"
    calibration.unlink()
    with pytest.raises(FileNotFoundError, match=r"down_00/calibration\.json"):
        read_scan(folder)
    with pytest.raises(FileNotFoundError, match="scan.json"):
        read_scan(tmp_path / "nothing")


def test_bad_calibration_and_pose_are_value_errors(tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"camera_matrix": [[1, 0], [0, 1]], "image_width": 4, "image_height": 3}))
    with pytest.raises(ValueError, match="calibration.json"):
        read_calibration(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_calibration(path)


def _write_generic(folder, rng, names=("a", "b")):
    for sub in ("left", "right", "labels", "disparity"):
        (folder / sub).mkdir(parents=True)
    poses = {}
    for k, name in enumerate(names):
        frame = _frame(name, rng)
        cv2.imwrite(str(folder / "left" / f"{name}.png"), frame.left[:, :, ::-1])
        cv2.imwrite(str(folder / "right" / f"{name}.png"), frame.right[:, :, ::-1])
        cv2.imwrite(str(folder / "labels" / f"{name}.png"), frame.class_map)
        np.save(folder / "disparity" / f"{name}.npy", frame.disparity)
        pose = frame.T_world_left.copy()
        pose[0, 3] += 0.3 * k  # the next slider stop
        poses[name] = pose.tolist()
    (folder / "poses.json").write_text(json.dumps(poses))


def _calibration(baseline=0.11):
    return {"camera_matrix": RIG.camera.K.tolist(), "dist_coeffs": [0] * 5, "image_width": W, "image_height": H,
            "T": [-baseline, 0.0, 0.0]}


def test_generic_folder_layout(tmp_path):
    rng = np.random.default_rng(1)
    _write_generic(tmp_path, rng)
    with pytest.raises(FileNotFoundError, match="calibration.json"):
        read_folder(tmp_path)
    (tmp_path / "calibration.json").write_text(json.dumps(_calibration()))
    scan = read_folder(tmp_path)
    assert [f.name for f in scan.frames] == ["a", "b"] and scan.metadata["layout"] == "generic"
    assert scan.frames[0].rig.baseline == pytest.approx(0.11)  # from |T|
    assert scan.frames[1].T_world_left[0, 3] - scan.frames[0].T_world_left[0, 3] == pytest.approx(0.3)
    assert scan.frames[0].class_map.dtype == np.uint8 and scan.frames[0].disparity.shape == (H, W)
    (tmp_path / "right" / "b.png").unlink()
    with pytest.raises(FileNotFoundError, match="right/b.png"):
        read_folder(tmp_path)


def test_generic_folder_reads_opencv_yaml(tmp_path):
    rng = np.random.default_rng(2)
    _write_generic(tmp_path, rng, names=("0",))
    storage = cv2.FileStorage(str(tmp_path / "calibration.yaml"), cv2.FILE_STORAGE_WRITE)
    storage.write("K", RIG.camera.K)
    storage.write("D", np.zeros((1, 5)))
    storage.write("image_width", W)
    storage.write("image_height", H)
    storage.write("baseline", 0.2)
    storage.release()
    scan = read_folder(tmp_path)
    assert scan.frames[0].rig.baseline == pytest.approx(0.2)
    assert np.allclose(scan.frames[0].rig.camera.K, RIG.camera.K)


def test_lab_layout_pairs_cam0_cam1_and_cam2_cam3(tmp_path):
    rng = np.random.default_rng(3)
    images = {cam: [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(3)] for cam in range(4)}
    for cam in range(4):
        (tmp_path / f"rectified_cam{cam}_images").mkdir()
        for i in (0, 1, 10):  # numeric order, not string order
            cv2.imwrite(str(tmp_path / f"rectified_cam{cam}_images" / f"{i}.png"), images[cam][min(i, 2)][:, :, ::-1])
    for pair in ("cams01", "cams23"):
        (tmp_path / f"disparities_{pair}").mkdir()
        for i in (0, 1, 10):
            np.save(tmp_path / f"disparities_{pair}" / f"{i}.npy", np.full((H, W), float(i), np.float32))
    calibration = {"cams01": _calibration(0.11), "cams23": _calibration(0.09)}
    (tmp_path / "calibration.json").write_text(json.dumps(calibration))
    with pytest.raises(FileNotFoundError, match="poses.json"):
        read_folder(tmp_path)
    pose = look_at([0, -1, 1.5], [0, 0, 1.5]).tolist()
    poses = {pair: {str(i): pose for i in (0, 1, 10)} for pair in ("cams01", "cams23")}
    (tmp_path / "poses.json").write_text(json.dumps(poses))
    scan = read_folder(tmp_path)
    assert scan.metadata["layout"] == "lab"
    assert [f.name for f in scan.frames] == [
        "cams01_0", "cams01_1", "cams01_10", "cams23_0", "cams23_1", "cams23_10"
    ]
    cams23_10 = scan.frame("cams23_10")
    assert np.array_equal(cams23_10.left, images[2][2]) and np.array_equal(cams23_10.right, images[3][2])
    assert cams23_10.rig.baseline == pytest.approx(0.09) and cams23_10.disparity[0, 0] == 10.0
    assert cams23_10.class_map is None


def test_frame_rejects_mismatched_shapes():
    rng = np.random.default_rng(4)
    good = _frame("f", rng)
    with pytest.raises(ValueError, match="left image"):
        Frame("f", good.left[:10], good.right, RIG, good.T_world_left)
    with pytest.raises(ValueError, match="class_map"):
        Frame("f", good.left, good.right, RIG, good.T_world_left, class_map=np.zeros((3, 3), np.uint8))
    with pytest.raises(ValueError, match="pose prior"):
        Frame("f", good.left, good.right, RIG, np.full((4, 4), np.nan))


def test_frame_size_mismatch_names_the_calibration_file(tmp_path):
    from phenoskel.datasets.scan import FrameSizeError, frame_from_files
    from phenoskel.geometry import PinholeCamera, StereoRig

    rig = StereoRig(PinholeCamera.from_fov(width=8, height=6, hfov_deg=60), baseline=0.1)
    image = np.zeros((6, 9, 3), dtype=np.uint8)
    with pytest.raises(FrameSizeError):
        Frame("f", image, image, rig, np.eye(4))
    with pytest.raises(ValueError, match=r"cal\.json: calibration image size 8x6 does not match frame 'f'"):
        frame_from_files(tmp_path / "cal.json", name="f", left=image, right=image, rig=rig, T_world_left=np.eye(4))
