"""Readers never leave the folder they read, and every wrong input fails with one line naming
the file and the field (scan.json, dataset.csv, calibration, class.png, checkpoints, models)."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pandas as pd
import pytest

from phenoskel.datasets import Frame, Scan, read_dataset_table, read_folder, read_scan, write_scan
from phenoskel.datasets.io import read_calibration
from phenoskel.geometry import PinholeCamera, StereoRig

W, H = 8, 6
RIG = StereoRig(PinholeCamera.from_fov(width=W, height=H, hfov_deg=60), baseline=0.1)


def _scan(tmp_path, name="s", frames=("f0", "f1")):
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    labels = rng.integers(0, 6, (H, W), dtype=np.uint8)
    scan = Scan(name, [Frame(f, image, image, RIG, np.eye(4), class_map=labels) for f in frames])
    return write_scan(scan, tmp_path / name, contact_sheet=False)


def _edit_index(folder, **changes):
    path = folder / "scan.json"
    index = json.loads(path.read_text())
    index.update(changes)
    path.write_text(json.dumps(index))
    return path


# --- 1. paths named in files stay inside the scan -------------------------------------------

def test_confine_refuses_absolute_parent_and_escaping_links(tmp_path):
    from phenoskel.datasets.schema import SchemaError, confine

    root = tmp_path / "scan"
    (root / "frames").mkdir(parents=True)
    assert confine(root, "frames/a") == root / "frames" / "a"
    for bad, why in [("/etc/passwd", "absolute"), ("../x", "outside"), ("frames/../../x", "outside"),
                     ("C:\\x", "absolute"), (12, "string"), ("", "relative path")]:
        with pytest.raises(SchemaError, match=rf"list\.txt: files\[0\]: .*{why}"):
            confine(root, bad, source="list.txt", field="files[0]")
    (root / "frames" / "link").symlink_to(tmp_path)
    with pytest.raises(SchemaError, match="symbolic link leading outside"):
        confine(root, "frames/link/secret")


def test_scan_json_frames_cannot_escape_the_scan(tmp_path):
    folder = _scan(tmp_path)
    outside = _scan(tmp_path, name="other", frames=("victim",))
    for name in (str(outside / "frames" / "victim"), "../../other/frames/victim", "sub/f0"):
        _edit_index(folder, frames=[name])
        with pytest.raises(ValueError, match=r"scan\.json: frames\[0\]: expected a plain frame name, not a path"):
            read_scan(folder)
    # a frame folder that is a symbolic link out of the scan is refused as well
    os.symlink(outside / "frames" / "victim", folder / "frames" / "linked")
    _edit_index(folder, frames=["linked"])
    with pytest.raises(ValueError, match=r"scan\.json: frames\[0\]: 'frames/linked' is a symbolic link leading outside"):
        read_scan(folder)


def test_dataset_csv_scan_column_is_a_plain_name(tmp_path):
    (tmp_path / "dataset.csv").write_text("scan,pruning_weight_kg\nvine_0,1.0\n../../etc,2.0\n")
    with pytest.raises(ValueError, match=r"dataset\.csv: row 2: column scan: expected a plain scan folder name"):
        read_dataset_table(tmp_path)


def test_real_scan_folder_refuses_images_linked_from_outside(tmp_path):
    folder = tmp_path / "real"
    for sub in ("left", "right"):
        (folder / sub).mkdir(parents=True)
    image = np.zeros((H, W, 3), np.uint8)
    cv2.imwrite(str(folder / "left" / "a.png"), image)
    cv2.imwrite(str(tmp_path / "secret.png"), image)
    os.symlink(tmp_path / "secret.png", folder / "right" / "a.png")
    (folder / "poses.json").write_text(json.dumps({"a": np.eye(4).tolist()}))
    (folder / "calibration.json").write_text(json.dumps(
        {"camera_matrix": RIG.camera.K.tolist(), "image_width": W, "image_height": H, "baseline_m": 0.1}))
    with pytest.raises(ValueError, match=r"'right/a\.png' is a symbolic link leading outside"):
        read_folder(folder)


# --- 2. schemas name the file and the field --------------------------------------------------

@pytest.mark.parametrize("frames, message", [
    ([12], r"frames\[0\]: expected a frame name \(string\), got 12"),
    (["f0", 12], r"frames\[1\]: expected a frame name \(string\), got 12"),
    ("f0", r"frames: expected a list, got 'f0'"),
    ({"f0": 1}, r"frames: expected a list"),
    (None, r"frames: expected a list, got None"),
    (["f0", "f0"], r"frames: expected distinct frame names"),
])
def test_scan_json_with_wrong_frames_names_the_field(tmp_path, frames, message):
    folder = _scan(tmp_path)
    _edit_index(folder, frames=frames)
    with pytest.raises(ValueError, match=rf"scan\.json: {message}"):
        read_scan(folder)


def test_scan_json_other_fields(tmp_path):
    folder = _scan(tmp_path)
    path = folder / "scan.json"
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"scan\.json: expected a phenoskel\.scan index"):
        read_scan(folder)
    path.write_text(json.dumps({"format": "phenoskel.scan", "version": 9, "frames": []}))
    with pytest.raises(ValueError, match="written by a newer phenoskel"):
        read_scan(folder)
    path.write_text(json.dumps({"format": "phenoskel.scan", "version": 1, "frames": [], "metadata": [1]}))
    with pytest.raises(ValueError, match=r"scan\.json: metadata: expected a mapping"):
        read_scan(folder)


@pytest.mark.parametrize("change, message", [
    ({"camera_matrix": [[1, 0], [0, 1]]}, r"camera_matrix: expected a 3x3 camera matrix \(9 numbers\)"),
    ({"camera_matrix": [["a"] * 3] * 3}, r"camera_matrix: expected a 3x3 camera matrix of finite numbers"),
    ({"image_width": 4.5}, r"image_width: expected a whole number, got 4\.5"),
    ({"image_width": -4}, r"image_width: input should be greater than 0"),
    ({"baseline_m": "far"}, r"baseline_m: expected a finite number, got 'far'"),
    ({"baseline_m": None, "T": None}, r"expected baseline_m \(metres\) or a non-zero T"),
    ({"dist_coeffs": [0, float("nan")]}, r"dist_coeffs: expected a list of distortion coefficients of finite numbers"),
])
def test_calibration_schema_names_the_field(tmp_path, change, message):
    values = {"camera_matrix": RIG.camera.K.tolist(), "image_width": W, "image_height": H, "baseline_m": 0.1}
    values.update(change)
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({k: v for k, v in values.items() if v is not None}))
    with pytest.raises(ValueError, match=rf"calibration\.json: {message}"):
        read_calibration(path)


def test_lab_calibration_names_the_pair(tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps({"cams01": {"camera_matrix": "K", "image_size": [W, H], "baseline": 0.1}}))
    with pytest.raises(ValueError, match=r"calibration\.json: cams01\.camera_matrix: expected a 3x3"):
        read_calibration(path, "cams01")


def test_segmentation_model_json_schema(tmp_path):
    from phenoskel.segmentation import DEFAULT_CHECKPOINT
    from phenoskel.segmentation.train import load_checkpoint

    weights = tmp_path / "m.pt"
    weights.write_bytes(DEFAULT_CHECKPOINT.read_bytes())
    meta = json.loads(DEFAULT_CHECKPOINT.with_suffix(".json").read_text())
    for change, message in [({"num_classes": "six"}, r"num_classes: expected a whole number, got 'six'"),
                            ({"model_kwargs": {"width": 10**7}}, r"model_kwargs\.width: input should be less than or equal to 4096"),
                            ({"model_kwargs": {"width": 512, "depth": 4}}, r"model_kwargs: width x 2\^depth: expected at most 4096"),
                            ({"model_kwargs": {"colour": 1}}, r"model_kwargs\.colour: unknown field"),
                            ({"model": "resnet"}, r"m\.json: cannot build the model it describes \(unknown model 'resnet'")]:
        (tmp_path / "m.json").write_text(json.dumps({**meta, **change}))
        with pytest.raises(ValueError, match=rf"m\.json: .*{message}" if "cannot" not in message else message):
            load_checkpoint(weights)


def test_pruning_model_json_schema(tmp_path):
    from phenoskel.vine.pruning import PruningModel

    path = tmp_path / "model.json"
    good = {"features": ["cane_voxels"], "mean": [1.0], "std": [2.0], "coef": [0.5], "intercept": 1.0}
    for change, message in [({"std": [0.0]}, r"std\[0\]: expected a positive number, got 0\.0"),
                            ({"coef": [1, 2]}, r"coef: expected one value per feature \(1\)"),
                            ({"features": "cane_voxels"}, r"features: expected a list"),
                            ({"intercept": "x"}, r"intercept: expected a finite number, got 'x'")]:
        path.write_text(json.dumps({**good, **change}))
        with pytest.raises(ValueError, match=rf"model\.json: {message}"):
            PruningModel.load(path)


# --- 3. non-UTF-8 files are named ------------------------------------------------------------

def test_non_utf8_json_names_the_file(tmp_path):
    from phenoskel.segmentation import DEFAULT_CHECKPOINT
    from phenoskel.segmentation.train import load_checkpoint
    from phenoskel.vine.pruning import PruningModel

    latin1 = '{"name": "vi\u00f1a"}'.encode("latin-1")
    folder = _scan(tmp_path)
    (folder / "scan.json").write_bytes(latin1)
    with pytest.raises(ValueError, match=r"s/scan\.json: not UTF-8 text"):
        read_scan(folder)
    calibration = tmp_path / "calibration.json"
    calibration.write_bytes(latin1)
    with pytest.raises(ValueError, match=r"calibration\.json: not UTF-8 text"):
        read_calibration(calibration)
    yaml = tmp_path / "calibration.yaml"
    yaml.write_bytes(b"%YAML:1.0\nname: vi\xf1a\n")
    with pytest.raises(ValueError, match=r"calibration\.yaml: not UTF-8 text"):
        read_calibration(yaml)
    (tmp_path / "m.pt").write_bytes(DEFAULT_CHECKPOINT.read_bytes())
    (tmp_path / "m.json").write_bytes(latin1)
    with pytest.raises(ValueError, match=r"m\.json: not UTF-8 text"):
        load_checkpoint(tmp_path / "m.pt")
    (tmp_path / "p.json").write_bytes(latin1)
    with pytest.raises(ValueError, match=r"p\.json: not UTF-8 text"):
        PruningModel.load(tmp_path / "p.json")


# --- 4. hostile and damaged checkpoints ------------------------------------------------------

class _Payload:
    """Pickles to a call of os.mkdir: what a hostile checkpoint would run when unpickled."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_hostile_or_damaged_checkpoint_is_refused_by_name(tmp_path):
    import torch

    from phenoskel.segmentation import DEFAULT_CHECKPOINT
    from phenoskel.segmentation.train import load_checkpoint

    weights = tmp_path / "model.pt"
    (tmp_path / "model.json").write_bytes(DEFAULT_CHECKPOINT.with_suffix(".json").read_bytes())
    marker = tmp_path / "payload_ran"
    torch.save({"weight": _Payload(marker)}, weights)
    for content in (None, b"not a checkpoint", DEFAULT_CHECKPOINT.read_bytes()[:500]):
        if content is not None:
            weights.write_bytes(content)
        with pytest.raises(ValueError) as caught:
            load_checkpoint(weights)
        message = str(caught.value)
        assert message == f"{weights}: not a phenoskel checkpoint, or damaged (it does not load as plain tensors)"
        assert "weights_only" not in message and "\n" not in message
    assert not marker.exists()
    torch.save(torch.zeros(3), weights)  # loads, but is no state_dict
    with pytest.raises(ValueError, match=r"model\.pt: not a phenoskel checkpoint \(holds a Tensor"):
        load_checkpoint(weights)


# --- 5. a wrong-size class.png names itself --------------------------------------------------

def test_wrong_size_class_png_names_the_label_file_and_both_sizes(tmp_path):
    folder = _scan(tmp_path)
    class_png = folder / "frames" / "f1" / "class.png"
    cv2.imwrite(str(class_png), np.zeros((H + 2, W + 1), np.uint8))
    with pytest.raises(ValueError) as caught:
        read_scan(folder)
    message = str(caught.value)
    assert message.startswith(f"{class_png}: class map is {W + 1}x{H + 2}")
    assert f"are {W}x{H}" in message and "calibration.json" not in message.split(":")[0]


# --- 7. text in numeric columns, empty tables ------------------------------------------------

def test_dataset_csv_text_in_a_number_column_names_file_row_and_column(tmp_path):
    (tmp_path / "dataset.csv").write_text("scan,pruning_weight_kg,frames\nvine_0,1.0,14\nvine_1,heavy,14\n")
    with pytest.raises(ValueError, match=r"dataset\.csv: row 2: column pruning_weight_kg: expected a number, got 'heavy'"):
        read_dataset_table(tmp_path)
    (tmp_path / "dataset.csv").write_text("")
    with pytest.raises(ValueError, match=r"dataset\.csv: empty file"):
        read_dataset_table(tmp_path)
    (tmp_path / "dataset.csv").write_text("name,weight\nvine_0,1\n")
    with pytest.raises(ValueError, match=r"dataset\.csv: no 'scan' column"):
        read_dataset_table(tmp_path)


def test_pruning_table_text_in_a_number_column_names_file_row_and_column(tmp_path):
    from phenoskel.vine.pruning import read_table

    path = tmp_path / "phenotypes.csv"
    path.write_text("scan,cane_voxels,pruning_weight\nvine_0,100,1.0\nvine_1,lots,1.2\n")
    with pytest.raises(ValueError, match=r"phenotypes\.csv: column cane_voxels, row 2 \(scan 'vine_1'\): expected a number, got 'lots'"):
        read_table(path)
    path.write_text("")
    with pytest.raises(ValueError, match=r"phenotypes\.csv: empty table"):
        read_table(path)
    path.write_text("scan,cane_voxels\nvine_0,1\n")
    assert read_table(path)["cane_voxels"].tolist() == [1]
    bad = tmp_path / "t.parquet"
    bad.write_bytes(b"PAR1 not really")
    with pytest.raises(ValueError, match=r"t\.parquet: not a readable parquet table"):
        read_table(bad)


# --- 9. label ids outside 0-5 ----------------------------------------------------------------

def test_class_png_with_ids_outside_0_to_5_is_refused_naming_the_ids(tmp_path):
    folder = _scan(tmp_path)
    class_png = folder / "frames" / "f0" / "class.png"
    labels = np.zeros((H, W), np.uint8)
    labels[0, :3] = [1, 7, 255]  # 255 is the pipeline's marker of thinned cane pixels
    cv2.imwrite(str(class_png), labels)
    with pytest.raises(ValueError, match=r"f0/class\.png: label ids \[7, 255\] are not class ids \(0 background"):
        read_scan(folder)
    assert read_scan(folder, labels=False).frames[0].class_map is None


def test_pruning_report_refuses_too_few_rows_per_parameter():
    from phenoskel.vine.pruning import PruningConfig, pruning_report

    rng = np.random.default_rng(0)
    columns = ("cane_voxels", "cordon_voxels", "pole_distance", "skeleton_length", "cane_pixels", "cane_area", "pruning_weight")
    table = pd.DataFrame({c: rng.uniform(1, 2, 12) for c in columns})
    with pytest.raises(ValueError, match=r"12 complete rows for a model of 6 parameters .* need at least 30"):
        pruning_report(table, config=PruningConfig(folds=2))
    assert pruning_report(table, config=PruningConfig(folds=2, min_rows_per_parameter=2)).rows_used == 12
